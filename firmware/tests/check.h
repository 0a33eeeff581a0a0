/* Minimal test runner: CHECK records a failure and continues. */
#ifndef KINBOT_CHECK_H
#define KINBOT_CHECK_H

#include <stdio.h>

extern int g_checks_failed;
extern const char *g_test_name;

#define CHECK(cond)                                                                    \
    do {                                                                               \
        if (!(cond)) {                                                                 \
            g_checks_failed++;                                                         \
            fprintf(stderr, "%s:%d: %s: CHECK(%s) failed\n", __FILE__, __LINE__,       \
                    g_test_name, #cond);                                               \
        }                                                                              \
    } while (0)

#define CHECK_EQ(a, b)                                                                 \
    do {                                                                               \
        long long va_ = (long long)(a), vb_ = (long long)(b);                          \
        if (va_ != vb_) {                                                              \
            g_checks_failed++;                                                         \
            fprintf(stderr, "%s:%d: %s: %s == %lld, expected %s == %lld\n", __FILE__,  \
                    __LINE__, g_test_name, #a, va_, #b, vb_);                          \
        }                                                                              \
    } while (0)

typedef void (*test_fn)(void);
typedef struct {
    const char *name;
    test_fn fn;
} test_case;

#endif
