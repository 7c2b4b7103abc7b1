/* Calling quadadrc's outer loop from flight-controller firmware (a Betaflight-style
 * scheduler task or an ESP-IDF FreeRTOS task at 200 Hz).
 *
 * The caller owns one qa_fw_task (static RAM = sizeof(qa_fw_task), no heap, no globals
 * here), fills it once with qa_fw_task_init, then on every tick passes the newest pose
 * (motion capture, or the EKF's estimate) and the reference of that instant, and gets
 * the setpoints an angle-mode inner loop takes: roll and pitch angles, a yaw rate and a
 * collective thrust. Build with -DQUADADRC_FLOAT=1 on a Cortex-M4F.
 *
 * In an ESP-IDF (FreeRTOS) task, for instance:
 *     qa_fw_task ctl;                                 (the task's own, or a static of the caller)
 *     qa_fw_task_init(&ctl, &params, first_pose.pos_m);
 *     for (;;) {
 *         vTaskDelayUntil(&wake, pdMS_TO_TICKS(5));   (200 Hz)
 *         mocap_latest(&pose);  trajectory_at(now, &ref);
 *         qa_fw_task_tick(&ctl, &pose, &ref, &sp);
 *         send_angle_setpoint(&sp);                    (MSP_SET_RAW_RC, CRSF, ...)
 *     }
 * A Betaflight-style scheduler calls qa_fw_task_tick from a task registered at 200 Hz.
 * core/mcu/mcu_main.c runs it under QEMU on the paper run's poses. */
#ifndef QA_FW_TASK_H
#define QA_FW_TASK_H
#include "quadadrc/outer_loop.h"

typedef struct {
    qa_real pos_m[3];          /* x, y, z in the world frame, z up */
    qa_real yaw_rad, pitch_rad, roll_rad; /* ψ, θ, φ (ZYX Euler) */
    int fresh;                 /* 0: no new measurement since the last tick */
} qa_fw_pose;

typedef struct {
    qa_real pos_m[3], vel_m_s[3], acc_m_s2[3];
    qa_real yaw_rad, yaw_rate_rad_s;
} qa_fw_reference;

typedef struct {
    qa_real roll_rad, pitch_rad;   /* φ*, θ* of eqs. (24)–(25), saturated */
    qa_real yaw_rate_rad_s;        /* heading loop output */
    qa_real thrust_n;              /* F of eq. (12), saturated */
    int saturated;                 /* bit 0: thrust limit, bit 1: angle limit */
} qa_fw_setpoint;

typedef struct {
    qa_outer loop;                 /* observers and gains: the whole per-vehicle state */
    unsigned long ticks;
} qa_fw_task;

/* QA_OK, or the status of qa_outer_init (the task is then unusable). */
int qa_fw_task_init(qa_fw_task *task, const qa_outer_params *params, const qa_real pos0_m[3]);
/* One 200 Hz tick: pose in, setpoints out. */
void qa_fw_task_tick(qa_fw_task *task, const qa_fw_pose *pose, const qa_fw_reference *ref,
                     qa_fw_setpoint *sp);
#endif
