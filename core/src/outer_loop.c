/* Outer ADRC position loop: observers + eqs. (12), (23)–(25) + heading loop. */
#include "quadadrc/outer_loop.h"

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

void qa_outer_step(qa_outer *c, const qa_real pose[6], int fresh, const qa_ref_sample *r,
                   qa_outer_output *out)
{
    qa_adrc_z_out zo;
    qa_adrc_xy_out xo;
    qa_real zr[3], vel_hat[2], xi_hat[2], psi = qa_isfinite(pose[3]) ? pose[3] : QA_R(0.0);
    qa_real yaw_err, rate;
    int i;
    for (i = 0; i < 3; i++) {
        out->pos_hat[i] = c->obs[i].x[0];
        out->vel_hat[i] = c->obs[i].x[1];
        out->xi_hat[i] = c->obs[i].x[2];
    }
    zr[0] = r->pos[2]; zr[1] = r->vel[2]; zr[2] = r->acc[2];
    qa_adrc_z(&c->p.z, zr, pose[2], out->vel_hat[2], out->xi_hat[2], pose[4], pose[5], &zo);
    for (i = 0; i < 2; i++) { vel_hat[i] = out->vel_hat[i]; xi_hat[i] = out->xi_hat[i]; }
    qa_adrc_xy(&c->p.xy, r->pos, r->vel, r->acc, pose, vel_hat, xi_hat, zo.u_z_applied, psi, &xo);
    out->thrust_n = zo.thrust_n;
    out->theta_ref = xo.theta_ref;
    out->phi_ref = xo.phi_ref;
    out->psi_ref = r->yaw;
    out->u[0] = xo.u_applied[0];
    out->u[1] = xo.u_applied[1];
    out->u[2] = zo.u_z_applied;
    out->sat_thrust = zo.saturated;
    out->sat_angle = xo.saturated;
    yaw_err = qa_wrap_pi(r->yaw - psi);
    rate = c->p.k_psi * yaw_err + (qa_isfinite(r->yaw_rate) ? r->yaw_rate : QA_R(0.0));
    out->yaw_rate_cmd = qa_clamp(rate, -c->p.yaw_rate_max, c->p.yaw_rate_max);
    /* observers advance with the applied inputs; a missing sample gives prediction only */
    for (i = 0; i < 3; i++) qa_gpio_step(&c->obs[i], fresh ? pose[i] : (qa_real)NAN, out->u[i]);
}
