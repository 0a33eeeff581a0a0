/* Host test runner: prints one line per failure and a final "N passed, M failed". */
#include "check.h"

int g_checks_failed;
const char *g_test_name;

void test_crc_check_value(void);
void test_every_safe_type_roundtrips(void);
void test_status_roundtrip(void);
void test_every_single_byte_error_is_rejected(void);
void test_garbage_never_crashes_and_resyncs(void);
void test_truncated_frame_dropped_after_gap(void);
void test_thesis_frames(void);
void test_golden_vectors(void);
void test_forward_reaches_target_within_one_count(void);
void test_turns_run_wheels_opposite(void);
void test_duty_respects_clamps(void);
void test_alignment_corrects_weak_motor(void);
void test_stall_fault(void);
void test_motion_waits_for_commit(void);
void test_resent_commit_does_not_restart(void);
void test_pending_expires(void);
void test_pause_resume_finishes_distance(void);
void test_stop_and_status(void);
void test_watchdog_fires(void);
void test_watchdog_ignores_garbage(void);
void test_thesis_mode_starts_at_once(void);
void test_app_loop_on_host_hal(void);

#define T(fn) {#fn, fn}
static const test_case tests[] = {
    T(test_crc_check_value),
    T(test_every_safe_type_roundtrips),
    T(test_status_roundtrip),
    T(test_every_single_byte_error_is_rejected),
    T(test_garbage_never_crashes_and_resyncs),
    T(test_truncated_frame_dropped_after_gap),
    T(test_thesis_frames),
    T(test_golden_vectors),
    T(test_forward_reaches_target_within_one_count),
    T(test_turns_run_wheels_opposite),
    T(test_duty_respects_clamps),
    T(test_alignment_corrects_weak_motor),
    T(test_stall_fault),
    T(test_motion_waits_for_commit),
    T(test_resent_commit_does_not_restart),
    T(test_pending_expires),
    T(test_pause_resume_finishes_distance),
    T(test_stop_and_status),
    T(test_watchdog_fires),
    T(test_watchdog_ignores_garbage),
    T(test_thesis_mode_starts_at_once),
    T(test_app_loop_on_host_hal),
};

int main(void)
{
    int passed = 0, failed = 0;
    size_t i;
    for (i = 0; i < sizeof tests / sizeof tests[0]; i++) {
        int before = g_checks_failed;
        g_test_name = tests[i].name;
        tests[i].fn();
        if (g_checks_failed == before) {
            passed++;
        } else {
            failed++;
            printf("FAIL %s\n", tests[i].name);
        }
    }
    printf("%d passed, %d failed\n", passed, failed);
    return failed ? 1 : 0;
}
