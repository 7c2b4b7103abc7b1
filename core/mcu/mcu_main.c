/* Test image for a Cortex-M4F under QEMU (mps2-an386), output through semihosting:
 *   1. every C unit test suite of core/tests, in single precision;
 *   2. the paper scenario's closed loop (observers, laws, attitude loop, paper plant),
 *      40 s at 1 ms, every logged row printed as the bit patterns of its floats;
 *   3. the firmware example (examples/firmware) at 200 Hz on the poses of that run,
 *      with qa_outer_step's instruction count (QEMU -icount, read through SysTick) and
 *      a check that the task and a direct qa_outer_step agree bit for bit.
 * tests/test_mcu_qemu.py parses the lines and compares them with the double build. */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include "quadadrc/sim.h"
#include "qa_fw_task.h"
#include "paper_config.h"

#define X(name) int name##_main(void);
QA_SUITES
#undef X

#define SYST_CSR (*(volatile uint32_t *)0xE000E010u)
#define SYST_RVR (*(volatile uint32_t *)0xE000E014u)
#define SYST_CVR (*(volatile uint32_t *)0xE000E018u)
#define FW_EVERY 1                /* every logged row (log_every = 5: 200 Hz) is one firmware tick */

static uint32_t bits(qa_real v)
{
    uint32_t u;
    memcpy(&u, &v, sizeof u);
    return u;
}

static uint32_t systick(void) { return SYST_CVR; }
static uint32_t elapsed(uint32_t start, uint32_t end) { return (start - end) & 0xFFFFFFu; }

/* SysTick ticks of a loop of 2·n instructions (subs + bne): instructions per tick */
static uint32_t ticks_of_loop(uint32_t n)
{
    uint32_t t0 = systick();
    __asm volatile ("1: subs %0, %0, #1\n\tbne 1b" : "+r"(n) :: "cc");
    return elapsed(t0, systick());
}

static int run_suites(void)
{
    int failed = 0, rc;
#define X(name) rc = name##_main(); printf("SUITE %s %s\n", #name, rc ? "FAIL" : "PASS"); failed += rc != 0;
    QA_SUITES
#undef X
    return failed;
}

static int run_paper(qa_real **buf, int *rows)
{
    qa_sim_config cfg = QA_PAPER_SIM_CONFIG;
    qa_sim_summary s;
    int st, sig, row;
    *rows = qa_sim_rows(&cfg);
    *buf = malloc(sizeof(qa_real) * (size_t)QA_SIG_COUNT * (size_t)*rows);
    if (!*buf) { printf("PAPER no memory for %d rows\n", *rows); return 1; }
    st = qa_sim_run(&cfg, *buf, *rows, &s);
    printf("PAPER status %d samples %d steps %d diverged %d\n", st, s.samples, s.steps, s.diverged);
    printf("PAPER_SUMMARY %08lx %08lx %08lx %08lx %08lx\n", (unsigned long)bits(s.position_error_rms_m),
           (unsigned long)bits(s.max_position_error_m), (unsigned long)bits(s.orientation_error_rms_rad),
           (unsigned long)bits(s.thrust_rms_n), (unsigned long)bits(s.torque_rms));
    for (row = 0; row < s.samples; row++) {
        printf("R");
        for (sig = 0; sig < QA_SIG_COUNT; sig++) printf(" %08lx", (unsigned long)bits((*buf)[sig * *rows + row]));
        printf("\n");
    }
    return st != QA_OK || s.diverged;
}

/* outer-loop parameters of the paper scenario at the firmware's 200 Hz */
static void fw_params(qa_outer_params *p)
{
    qa_sim_config cfg = QA_PAPER_SIM_CONFIG;
    *p = cfg.outer_loop;
    p->period_s = QA_R(0.005);
    p->k_psi = QA_R(2.0);          /* [ours] 1/s, heading error → yaw rate */
    p->yaw_rate_max = QA_R(3.0);   /* [ours] rad/s */
}

static int run_firmware(const qa_real *buf, int rows)
{
    qa_sim_config cfg = QA_PAPER_SIM_CONFIG;
    qa_outer_params p;
    qa_fw_task task;
    qa_outer direct;
    qa_real pos0[3];
    uint32_t calib = ticks_of_loop(1000000u), ticks_task = 0, ticks_step = 0;
    unsigned long n = 0;
    int row, i, st;
    fw_params(&p);
    for (i = 0; i < 3; i++) pos0[i] = buf[(QA_SIG_X + i) * rows];
    if ((st = qa_fw_task_init(&task, &p, pos0)) != QA_OK || qa_outer_init(&direct, &p, pos0, NULL) != QA_OK) {
        printf("FW init failed %d\n", st);
        return 1;
    }
    printf("FW_SIZES outer %u task %u params %u\n", (unsigned)sizeof(qa_outer), (unsigned)sizeof(qa_fw_task),
           (unsigned)sizeof(qa_outer_params));
    printf("CALIB %u ticks for 2000000 instructions\n", (unsigned)calib);
    for (row = 0; row < rows; row += FW_EVERY, n++) {
        qa_fw_pose pose;
        qa_fw_reference ref;
        qa_fw_setpoint sp;
        qa_ref_sample r;
        qa_outer_output out;
        qa_real measured[6];
        uint32_t t0;
        qa_real t = buf[QA_SIG_T * rows + row];
        for (i = 0; i < 6; i++) measured[i] = buf[(QA_SIG_X + i) * rows + row];
        for (i = 0; i < 3; i++) pose.pos_m[i] = measured[i];
        pose.yaw_rad = measured[3]; pose.pitch_rad = measured[4]; pose.roll_rad = measured[5];
        pose.fresh = 1;
        qa_reference_eval(&cfg.reference, t, &r);
        for (i = 0; i < 3; i++) { ref.pos_m[i] = r.pos[i]; ref.vel_m_s[i] = r.vel[i]; ref.acc_m_s2[i] = r.acc[i]; }
        ref.yaw_rad = r.yaw; ref.yaw_rate_rad_s = r.yaw_rate;
        t0 = systick();
        qa_fw_task_tick(&task, &pose, &ref, &sp);
        ticks_task += elapsed(t0, systick());
        t0 = systick();
        qa_outer_step(&direct, measured, 1, &r, &out);
        ticks_step += elapsed(t0, systick());
        printf("F %08lx %08lx %08lx %08lx %d\n", (unsigned long)bits(sp.roll_rad), (unsigned long)bits(sp.pitch_rad),
               (unsigned long)bits(sp.yaw_rate_rad_s), (unsigned long)bits(sp.thrust_n), sp.saturated);
        if (bits(out.thrust_n) != bits(sp.thrust_n) || bits(out.phi_ref) != bits(sp.roll_rad)) {
            printf("FW task and direct qa_outer_step disagree at tick %lu\n", n);
            return 1;
        }
    }
    printf("FW_COUNT ticks %lu systick_task %u systick_step %u\n", n, (unsigned)ticks_task, (unsigned)ticks_step);
    return 0;
}

int main(void)
{
    qa_real *buf = NULL;
    int rows = 0, failed;
    SYST_RVR = 0xFFFFFFu;
    SYST_CVR = 0;
    SYST_CSR = 5u;                 /* enable, processor clock, no interrupt */
    failed = run_suites();
    failed += run_paper(&buf, &rows);
    if (buf) failed += run_firmware(buf, rows);
    printf("RESULT %s\n", failed ? "FAIL" : "PASS");
    return failed ? 1 : 0;
}
