/* Outer ADRC position loop: observers + eqs. (12), (23)–(25) + heading loop. */
#include "quadadrc/outer_loop.h"

/* d of the loop delay in controller periods (qa_outer_check bounds it) */
static long outer_delay(const qa_outer_params *p)
{
    qa_real d = (p->pose_latency_s + p->input_latency_s) / p->period_s;
    if (!(d < (qa_real)(QA_OUTER_MAX_DELAY + 1))) return QA_OUTER_MAX_DELAY + 1;
    return (long)(d + QA_R(0.5));
}

/* the latencies: finite, not negative, a delay the input history holds */
static int latency_check(const qa_outer_params *p)
{
    if (!qa_isfinite(p->pose_latency_s) || !qa_isfinite(p->input_latency_s)) return QA_ERR_NONFINITE;
    if (p->pose_latency_s < 0 || p->input_latency_s < 0) return QA_ERR_PARAM;
    return outer_delay(p) > QA_OUTER_MAX_DELAY ? QA_ERR_CAPACITY : QA_OK;
}

/* the input sent k samples before the newest one in the history (k <= QA_OUTER_MAX_DELAY) */
static qa_real sent_before(const qa_outer *c, int axis, int k)
{
    return c->u_hist[axis][(c->head + QA_OUTER_MAX_DELAY + 1 - k) % (QA_OUTER_MAX_DELAY + 1)];
}

/* the checks of qa_outer_check, designing the three observers into obs on the way */
static int outer_design(const qa_outer_params *p, qa_gpio obs[3])
{
    int i, st;
    if (!p) return QA_ERR_NULL;
    if (!qa_isfinite(p->period_s) || !qa_isfinite(p->k_psi) || !qa_isfinite(p->yaw_rate_max) ||
        !qa_isfinite(p->g))
        return QA_ERR_NONFINITE;
    if (p->period_s <= 0) return QA_ERR_DT;
    if (p->k_psi < 0 || p->yaw_rate_max < 0 || p->g < 0) return QA_ERR_PARAM;
    if (p->estimator_form != QA_FORM_PREDICTOR && p->estimator_form != QA_FORM_CURRENT) return QA_ERR_METHOD;
    if (p->observer_input != QA_OBS_INPUT_COMMANDED && p->observer_input != QA_OBS_INPUT_ATTITUDE)
        return QA_ERR_METHOD;
    if (!qa_isfinite(p->inner_lag_s)) return QA_ERR_NONFINITE;
    if (p->inner_lag_s < 0 || p->inner_lag_s > QA_R(1.0)) return QA_ERR_PARAM;
    if ((st = latency_check(p)) != QA_OK) return st;
    for (i = 0; i < 3; i++)
        if ((st = qa_gpio_init(&obs[i], p->obs[i].r, p->obs[i].lambda, p->period_s, p->observer_method)) != QA_OK)
            return st;
    if ((st = qa_adrc_z_check(&p->z)) != QA_OK) return st;
    return qa_adrc_xy_check(&p->xy);
}

int qa_outer_check(const qa_outer_params *p)
{
    qa_gpio tmp[3];
    return outer_design(p, tmp);
}

int qa_outer_init(qa_outer *c, const qa_outer_params *p, const qa_real pos[3], const qa_real vel[3])
{
    qa_gpio obs[3];
    int i, st;
    if (!c || !p) return QA_ERR_NULL;
    if ((st = outer_design(p, obs)) != QA_OK) return st; /* each observer designed once */
    c->p = *p;
    c->u_model[0] = c->u_model[1] = 0;
    c->delay = (int)outer_delay(p);
    c->head = 0;
    for (i = 0; i <= QA_OUTER_MAX_DELAY; i++) { /* the hover's inputs, consistent with ẑ3 = −g */
        c->u_hist[0][i] = 0; c->u_hist[1][i] = 0; c->u_hist[2][i] = p->g;
    }
    for (i = 0; i < 3; i++) {
        qa_real x[QA_GPIO_MAX_N] = {0};
        c->obs[i] = obs[i];
        x[0] = pos ? pos[i] : QA_R(0.0);
        x[1] = vel ? vel[i] : QA_R(0.0);
        if (i == 2) x[2] = -p->g;
        qa_gpio_set_state(&c->obs[i], x);
    }
    return QA_OK;
}

int qa_outer_set_latency(qa_outer *c, qa_real pose_latency_s, qa_real input_latency_s)
{
    qa_outer_params p;
    int st;
    if (!c) return QA_ERR_NULL;
    p = c->p;
    p.pose_latency_s = pose_latency_s;
    p.input_latency_s = input_latency_s;
    if ((st = latency_check(&p)) != QA_OK) return st;
    c->p = p;
    c->delay = (int)outer_delay(&p);
    return QA_OK;
}

void qa_outer_step(qa_outer *c, const qa_real pose[6], int fresh, const qa_ref_sample *r,
                   qa_outer_output *out)
{
    qa_adrc_z_out zo;
    qa_adrc_xy_out xo;
    qa_real zr[3], vel_hat[2], xi_hat[2], acc_ref[2], u_att[2], u_cmd[3], u_feed[3], est[QA_GPIO_MAX_N], q[3];
    qa_ref_sample rs;
    qa_real psi = qa_isfinite(pose[3]) ? pose[3] : QA_R(0.0), tau = c->p.inner_lag_s;
    qa_real yaw_err, rate;
    int i, j, attitude_input;
    for (i = 0; i < 3; i++) {
        if (c->p.estimator_form == QA_FORM_CURRENT && fresh) qa_gpio_current(&c->obs[i], pose[i], est);
        else for (j = 0; j < c->obs[i].n; j++) est[j] = c->obs[i].x[j];
        if (c->delay > 0) /* Smith predictor: the plant over the loop delay with the inputs sent since */
            for (j = c->delay - 1; j >= 0; j--) qa_gpio_predict(&c->obs[i], est, sent_before(c, i, j));
        out->pos_hat[i] = est[0];
        out->vel_hat[i] = est[1];
        out->xi_hat[i] = est[2];
        q[i] = c->delay > 0 ? est[0] : pose[i]; /* the position the laws compare */
    }
    if (c->p.input_latency_s > 0) { /* the reference where the output lands */
        qa_real h = c->p.input_latency_s;
        for (i = 0; i < 3; i++) {
            qa_real jk = qa_isfinite(r->jerk[i]) ? r->jerk[i] : QA_R(0.0), sn = qa_isfinite(r->snap[i]) ? r->snap[i] : QA_R(0.0);
            rs.pos[i] = r->pos[i] + h * (r->vel[i] + h * (r->acc[i] / QA_R(2.0) + h * jk / QA_R(6.0)));
            rs.vel[i] = r->vel[i] + h * (r->acc[i] + h * jk / QA_R(2.0));
            rs.acc[i] = r->acc[i] + h * (jk + h * sn / QA_R(2.0));
            rs.jerk[i] = jk + h * sn;
            rs.snap[i] = sn;
        }
        rs.yaw = r->yaw; rs.yaw_rate = r->yaw_rate; rs.yaw_acc = r->yaw_acc;
        r = &rs;
    }
    zr[0] = r->pos[2]; zr[1] = r->vel[2]; zr[2] = r->acc[2];
    qa_adrc_z(&c->p.z, zr, q[2], out->vel_hat[2], out->xi_hat[2], pose[4], pose[5], &zo);
    for (i = 0; i < 2; i++) { vel_hat[i] = out->vel_hat[i]; xi_hat[i] = out->xi_hat[i]; acc_ref[i] = r->acc[i]; }
    /* (13) at the measured attitude and the applied thrust: the acceleration the drone has */
    attitude_input = c->p.observer_input == QA_OBS_INPUT_ATTITUDE && qa_isfinite(pose[4]) && qa_isfinite(pose[5]);
    if (attitude_input) qa_xy_accel_from_angles(pose[4], pose[5], psi, zo.u_z_applied, &u_att[0], &u_att[1]);
    if (tau > 0) {
        /* lead by the inner loop's τ: u + τ u̇, u̇ = j* − k1 (â − a*) − k0 (v̂ − v*) from (23),
         * â the acceleration estimate; u is linear in a*, so the lead enters as a* + τ u̇ */
        for (i = 0; i < 2; i++) {
            qa_real a_hat = (attitude_input ? u_att[i] : c->u_model[i]) + xi_hat[i];
            qa_real jerk = qa_isfinite(r->jerk[i]) ? r->jerk[i] : QA_R(0.0);
            qa_real lead = jerk - c->p.xy.k1[i] * (a_hat - r->acc[i]) - c->p.xy.k0[i] * (vel_hat[i] - r->vel[i]);
            if (qa_isfinite(lead)) acc_ref[i] += tau * lead;
        }
    }
    qa_adrc_xy(&c->p.xy, r->pos, r->vel, acc_ref, q, vel_hat, xi_hat, zo.u_z_applied, psi, &xo);
    for (i = 0; i < 2; i++) {
        u_cmd[i] = xo.u_applied[i];
        if (tau > 0) {
            /* the inner-loop model's response over this period (exact first order; the
             * observers get its mean over the period) */
            qa_real prev = c->u_model[i], alpha = QA_R(1.0) - QA_EXP(-c->p.period_s / tau);
            c->u_model[i] = prev + alpha * (xo.u_applied[i] - prev);
            if (!qa_isfinite(c->u_model[i])) c->u_model[i] = 0;
            u_cmd[i] = QA_R(0.5) * (prev + c->u_model[i]);
        }
    }
    u_cmd[2] = zo.u_z_applied;
    /* the history holds what was sent (the prediction over the delay uses it); the
     * observers get the inputs at the pose's instant: those sent d samples ago, or (13)
     * at the measured attitude, which is already the pose's instant */
    c->head = (c->head + 1) % (QA_OUTER_MAX_DELAY + 1);
    for (i = 0; i < 3; i++) {
        c->u_hist[i][c->head] = u_cmd[i];
        u_feed[i] = sent_before(c, i, c->delay);
        if (i < 2 && attitude_input) u_feed[i] = u_att[i];
    }
    out->thrust_n = zo.thrust_n;
    out->theta_ref = xo.theta_ref;
    out->phi_ref = xo.phi_ref;
    out->psi_ref = r->yaw;
    for (i = 0; i < 3; i++) out->u[i] = u_feed[i];
    out->sat_thrust = zo.saturated;
    out->sat_angle = xo.saturated;
    yaw_err = qa_wrap_pi(r->yaw - psi);
    rate = c->p.k_psi * yaw_err + (qa_isfinite(r->yaw_rate) ? r->yaw_rate : QA_R(0.0));
    out->yaw_rate_cmd = qa_clamp(rate, -c->p.yaw_rate_max, c->p.yaw_rate_max);
    /* observers advance with the inputs they are fed; a missing sample gives prediction only */
    for (i = 0; i < 3; i++) qa_gpio_step(&c->obs[i], fresh ? pose[i] : (qa_real)NAN, u_feed[i]);
}
