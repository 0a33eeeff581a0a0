/* Every line of vectors/protocol.txt through the C parser and encoder. */
#include <ctype.h>
#include <stdlib.h>
#include <string.h>

#include "../core/proto.h"
#include "check.h"

#ifndef VECTORS_PATH
#define VECTORS_PATH "vectors/protocol.txt"
#endif

int g_vectors_checked;

static char *trim(char *s)
{
    char *e;
    while (*s && isspace((unsigned char)*s)) {
        s++;
    }
    e = s + strlen(s);
    while (e > s && isspace((unsigned char)e[-1])) {
        *--e = '\0';
    }
    return s;
}

static size_t parse_hex(const char *s, uint8_t *out, size_t max)
{
    size_t n = 0;
    while (*s) {
        char *end;
        unsigned long v;
        while (*s == ' ') {
            s++;
        }
        if (!*s) {
            break;
        }
        v = strtoul(s, &end, 16);
        if (end == s || n >= max) {
            return (size_t)-1;
        }
        out[n++] = (uint8_t)v;
        s = end;
    }
    return n;
}

static void describe(proto_mode mode, const proto_frame *f, char *out, size_t max)
{
    if (f->type == PT_STATUS) {
        if (mode == PROTO_MODE_THESIS) {
            snprintf(out, max, "T travelled=%u", (unsigned)f->travelled);
        } else {
            snprintf(out, max, "T req=%u cmd=%u state=%u reason=%u travelled=%u left=%u right=%u",
                     (unsigned)f->req, (unsigned)f->cmd, (unsigned)f->state,
                     (unsigned)f->reason, (unsigned)f->travelled, (unsigned)f->left,
                     (unsigned)f->right);
        }
    } else if (mode == PROTO_MODE_THESIS) {
        snprintf(out, max, "%c arg=%u", f->type, (unsigned)f->arg);
    } else {
        snprintf(out, max, "%c seq=%u arg=%u", f->type, (unsigned)f->seq, (unsigned)f->arg);
    }
}

static void check_line(char *line, int lineno)
{
    char *fields[4];
    int nf = 0;
    char *tok, *hash;
    char kind[8], mode_s[8];
    uint8_t data[256];
    size_t n, i;
    proto_mode mode;
    proto_parser p;
    proto_frame frames[16];
    size_t got = 0;
    char got_text[1024];

    hash = strchr(line, '#');
    if (hash) {
        *hash = '\0';
    }
    line = trim(line);
    if (!*line) {
        return;
    }
    for (tok = strtok(line, "|"); tok && nf < 4; tok = strtok(NULL, "|")) {
        fields[nf++] = trim(tok);
    }
    kind[0] = mode_s[0] = '\0';
    if (sscanf(fields[0], "%7s %7s", kind, mode_s) < 1) {
        fprintf(stderr, "vectors:%d: malformed\n", lineno);
        g_checks_failed++;
        return;
    }
    if (strcmp(kind, "crc") == 0) {
        if (nf < 2) {
            /* empty data field collapses under strtok: "crc |  | 00" */
            g_checks_failed++;
            return;
        }
        if (nf == 2) {
            CHECK_EQ(proto_crc8(data, 0), strtoul(fields[1], NULL, 16));
        } else {
            n = parse_hex(fields[1], data, sizeof data);
            CHECK_EQ(proto_crc8(data, n), strtoul(fields[2], NULL, 16));
        }
        g_vectors_checked++;
        return;
    }
    if (nf != 4) {
        fprintf(stderr, "vectors:%d: expected 4 fields\n", lineno);
        g_checks_failed++;
        return;
    }
    mode = strcmp(mode_s, "thesis") == 0 ? PROTO_MODE_THESIS : PROTO_MODE_SAFE;
    n = parse_hex(fields[1], data, sizeof data);
    CHECK(n != (size_t)-1);
    proto_parser_init(&p, mode);
    for (i = 0; i < n; i++) {
        proto_frame f;
        int r = proto_feed(&p, data[i], &f);
        while (r) {
            if (got < 16) {
                frames[got++] = f;
            }
            r = proto_pending(&p, &f);
        }
    }
    got_text[0] = '\0';
    if (got == 0) {
        strcpy(got_text, "-");
    }
    for (i = 0; i < got; i++) {
        char one[256];
        describe(mode, &frames[i], one, sizeof one);
        if (i) {
            strcat(got_text, " ; ");
        }
        strcat(got_text, one);
    }
    if (strcmp(got_text, fields[2]) != 0) {
        fprintf(stderr, "vectors:%d: decoded '%s', expected '%s'\n", lineno, got_text, fields[2]);
        g_checks_failed++;
    }
    CHECK_EQ(p.rejects, strtol(fields[3] + strlen("rejects="), NULL, 10));
    if (strcmp(kind, "enc") == 0) {
        uint8_t again[PROTO_MAX_FRAME];
        CHECK_EQ(got, 1);
        if (got == 1) {
            size_t m = proto_encode(mode, &frames[0], again);
            CHECK_EQ(m, n);
            if (m == n && memcmp(again, data, n) != 0) {
                fprintf(stderr, "vectors:%d: re-encoding differs\n", lineno);
                g_checks_failed++;
            }
        }
    }
    g_vectors_checked++;
}

void test_golden_vectors(void)
{
    FILE *fp = fopen(VECTORS_PATH, "r");
    char line[2048];
    int lineno = 0;
    CHECK(fp != NULL);
    if (!fp) {
        return;
    }
    while (fgets(line, sizeof line, fp)) {
        lineno++;
        check_line(line, lineno);
    }
    fclose(fp);
    CHECK(g_vectors_checked > 40);
}
