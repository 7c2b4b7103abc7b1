/* The 200 Hz outer-loop task of qa_fw_task.h: named firmware structs at the edges,
 * qa_outer_step in the middle (PX4's setInputSetpoint / update / getAttitudeSetpoint). */
#include <string.h>
#include "qa_fw_task.h"

int qa_fw_task_init(qa_fw_task *task, const qa_outer_params *params, const qa_real pos0_m[3])
{
    task->ticks = 0;
    return qa_outer_init(&task->loop, params, pos0_m, (const qa_real *)0);
}

void qa_fw_task_tick(qa_fw_task *task, const qa_fw_pose *pose, const qa_fw_reference *ref,
                     qa_fw_setpoint *sp)
{
    qa_real measured[6];
    qa_ref_sample r;
    qa_outer_output out;
    int i;
    memset(&r, 0, sizeof r);       /* jerk, snap, yaw_acc: unused by the outer loop */
    for (i = 0; i < 3; i++) {
        measured[i] = pose->pos_m[i];
        r.pos[i] = ref->pos_m[i];
        r.vel[i] = ref->vel_m_s[i];
        r.acc[i] = ref->acc_m_s2[i];
    }
    measured[3] = pose->yaw_rad;   /* qa_outer_step's pose order: x, y, z, ψ, θ, φ */
    measured[4] = pose->pitch_rad;
    measured[5] = pose->roll_rad;
    r.yaw = ref->yaw_rad;
    r.yaw_rate = ref->yaw_rate_rad_s;
    qa_outer_step(&task->loop, measured, pose->fresh, &r, &out);
    sp->roll_rad = out.phi_ref;
    sp->pitch_rad = out.theta_ref;
    sp->yaw_rate_rad_s = out.yaw_rate_cmd;
    sp->thrust_n = out.thrust_n;
    sp->saturated = (out.sat_thrust ? 1 : 0) | (out.sat_angle ? 2 : 0);
    task->ticks++;
}
