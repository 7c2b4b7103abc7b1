/* Closed-loop stepper: reference → outer law → attitude law → plant, logging each sample. */
#include "quadadrc/sim.h"

static const char *const signal_names[QA_SIG_COUNT] = {
    "t_s",
    "x_m", "y_m", "z_m", "psi_rad", "theta_rad", "phi_rad",
    "vx_mps", "vy_mps", "vz_mps", "psi_rate_radps", "theta_rate_radps", "phi_rate_radps",
    "x_ref_m", "y_ref_m", "z_ref_m",
    "vx_ref_mps", "vy_ref_mps", "vz_ref_mps",
    "ax_ref_mps2", "ay_ref_mps2", "az_ref_mps2",
    "psi_ref_rad", "theta_ref_rad", "phi_ref_rad",
    "thrust_n", "tau_psi_radps2", "tau_theta_radps2", "tau_phi_radps2",
    "u_x_mps2", "u_y_mps2", "u_z_mps2",
    "x_hat_m", "y_hat_m", "z_hat_m",
    "vx_hat_mps", "vy_hat_mps", "vz_hat_mps",
    "xi_x_hat_mps2", "xi_y_hat_mps2", "xi_z_hat_mps2",
    "e_psi_hat_rad", "e_theta_hat_rad", "e_phi_hat_rad",
    "e_psi_rate_hat_radps", "e_theta_rate_hat_radps", "e_phi_rate_hat_radps",
    "xi_psi_hat_radps2", "xi_theta_hat_radps2", "xi_phi_hat_radps2",
    "xi_x_mps2", "xi_y_mps2", "xi_z_mps2", "xi_psi_radps2", "xi_theta_radps2", "xi_phi_radps2",
    "thrust_saturated", "angle_saturated"
};

const char *qa_signal_name(int sig)
{
    if (sig < 0 || sig >= QA_SIG_COUNT) return 0;
    return signal_names[sig];
}

int qa_sim_check(const qa_sim_config *c)
{
    int i, st;
    if (!c) return QA_ERR_NULL;
    if ((st = qa_paper_plant_check(&c->plant)) != QA_OK) return st;
    if ((st = qa_reference_check(&c->reference)) != QA_OK) return st;
    if (!qa_all_finite(c->x0, QA_STATE_N) || !qa_isfinite(c->dt_s) || !qa_isfinite(c->outer_loop.period_s) ||
        !qa_isfinite(c->duration_s) || !qa_isfinite(c->transient_s))
        return QA_ERR_NONFINITE;
    if (c->dt_s <= 0 || c->outer_loop.period_s <= 0 || c->dt_s > c->outer_loop.period_s * (1 + QA_R(1e-9))) return QA_ERR_DT;
    if (qa_multiple_of(c->outer_loop.period_s, c->dt_s) < 1 || qa_multiple_of(c->duration_s, c->outer_loop.period_s) < 1) return QA_ERR_DT;
    if (qa_multiple_of(c->duration_s, c->outer_loop.period_s) > 2000000000L) return QA_ERR_PARAM;
    if (c->integrator != QA_INT_EULER && c->integrator != QA_INT_RK4) return QA_ERR_METHOD;
    if (c->log_every < 1) return QA_ERR_PARAM;
    if ((st = qa_adrc_z_check(&c->outer_loop.z)) != QA_OK) return st;
    if ((st = qa_adrc_xy_check(&c->outer_loop.xy)) != QA_OK) return st;
    if (c->outer == QA_OUTER_ADRC || c->attitude == QA_ATT_ADRC) {
        qa_gpio tmp;
        if (c->outer == QA_OUTER_ADRC) {
            qa_outer_params op = c->outer_loop;
            op.k_psi = 0; op.yaw_rate_max = 0; /* unused here (see sim.h) */
            if ((st = qa_outer_check(&op)) != QA_OK) return st;
        }
        for (i = 0; i < 3; i++) {
            if (c->attitude == QA_ATT_ADRC) {
                if ((st = qa_gpio_init(&tmp, c->obs_att[i].r, c->obs_att[i].lambda, c->outer_loop.period_s, c->outer_loop.observer_method)) != QA_OK)
                    return st;
                if ((st = qa_adrc_att_check(&c->att[i])) != QA_OK) return st;
            }
        }
    }
    if (c->outer == QA_OUTER_CT || c->attitude == QA_ATT_CT) {
        if (c->ct_rate_source != QA_RATE_TRUE && c->ct_rate_source != QA_RATE_RED) return QA_ERR_METHOD;
        if (!qa_isfinite(c->red_L_pos) || !qa_isfinite(c->red_L_att)) return QA_ERR_NONFINITE;
        if (c->red_L_pos <= 0 || c->red_L_att <= 0) return QA_ERR_PARAM;
        for (i = 0; i < 3; i++) {
            if (c->outer == QA_OUTER_CT && (st = qa_ct_check(&c->ct_pos[i])) != QA_OK) return st;
            if (c->attitude == QA_ATT_CT && (st = qa_ct_check(&c->ct_att[i])) != QA_OK) return st;
        }
    }
    for (i = 0; i < 3; i++) {
        if (c->outer == QA_OUTER_PID && (st = qa_pid_check(&c->pid_pos[i])) != QA_OK) return st;
        if (c->attitude == QA_ATT_PID && (st = qa_pid_att_check(&c->pid_att[i])) != QA_OK) return st;
    }
    if (c->outer < QA_OUTER_ADRC || c->outer > QA_OUTER_PID) return QA_ERR_METHOD;
    if (c->attitude < QA_ATT_ADRC || c->attitude > QA_ATT_PID) return QA_ERR_METHOD;
    return QA_OK;
}

int qa_sim_rows(const qa_sim_config *c)
{
    long n;
    if (!c || c->outer_loop.period_s <= 0 || c->log_every < 1) return 0;
    n = qa_multiple_of(c->duration_s, c->outer_loop.period_s);
    if (n < 1) return 0;
    return (int)(n / c->log_every + 1); /* samples k = 0, log_every, ..., <= n */
}

/* Everything a run keeps between controller samples. */
typedef struct {
    qa_outer outer;
    qa_outer_output outer_out;
    qa_gpio obs_att[3];
    qa_ct_state ct_pos[3], ct_att[3];
    qa_red red_pos[3], red_att[3];
    qa_pid_state pid_pos[3], pid_att[3];
    qa_real eta_ref_prev[3];
    int started;
} sim_memory;

typedef struct {
    qa_real thrust, tau[3], u[3], eta_ref[3];
    qa_real e_att[3]; /* η − η*, ψ wrapped: the attitude error of this sample */
    int sat_thrust, sat_angle, sat_torque;
} sim_controls;

static void init_memory(const qa_sim_config *c, sim_memory *m)
{
    int i;
    if (c->outer == QA_OUTER_ADRC) {
        qa_outer_params op = c->outer_loop;
        op.k_psi = 0;          /* the paper model takes τψ directly: no rate-commanded yaw */
        op.yaw_rate_max = 0;
        qa_outer_init(&m->outer, &op, &c->x0[QA_S_X], &c->x0[QA_S_VX]);
        if (!c->observer_init_from_state) {
            qa_real zero[QA_GPIO_MAX_N] = {0};
            for (i = 0; i < 3; i++) qa_gpio_set_state(&m->outer.obs[i], zero);
        }
    }
    for (i = 0; i < 3; i++) {
        if (c->attitude == QA_ATT_ADRC)
            qa_gpio_init(&m->obs_att[i], c->obs_att[i].r, c->obs_att[i].lambda, c->outer_loop.period_s, c->outer_loop.observer_method);
        m->ct_pos[i].nu = 0; m->ct_att[i].nu = 0;
        qa_red_init(&m->red_pos[i], c->red_L_pos);
        qa_red_init(&m->red_att[i], c->red_L_att);
        m->pid_pos[i].started = 0; m->pid_att[i].started = 0;
        m->eta_ref_prev[i] = 0;
    }
    m->started = 0;
}

/* Outer law: F, (u_x, u_y, u_z) applied, θ*, φ*; ψ* comes from the reference. */
static void outer_step(const qa_sim_config *c, sim_memory *m, const qa_real *s,
                       const qa_ref_sample *r, sim_controls *u)
{
    qa_adrc_z_out zo;
    qa_adrc_xy_out xo;
    qa_real ts = c->outer_loop.period_s, psi = s[QA_S_PSI];
    int i;
    if (c->outer == QA_OUTER_ADRC) {
        /* the shared outer loop; it also advances its observers with the applied inputs */
        qa_outer_output *o = &m->outer_out;
        qa_outer_step(&m->outer, s, 1, r, o);
        u->thrust = o->thrust_n;
        for (i = 0; i < 3; i++) u->u[i] = o->u[i];
        u->eta_ref[0] = r->yaw; u->eta_ref[1] = o->theta_ref; u->eta_ref[2] = o->phi_ref;
        u->sat_thrust = o->sat_thrust; u->sat_angle = o->sat_angle;
        return;
    } else {
        qa_real v[3], uxy[2];
        for (i = 0; i < 3; i++) {
            qa_real sig = s[i] - r->pos[i];
            if (c->outer == QA_OUTER_CT) {
                qa_real sdot = (c->ct_rate_source == QA_RATE_RED) ? qa_red_step(&m->red_pos[i], sig, ts)
                                                                  : s[QA_S_VX + i] - r->vel[i];
                v[i] = qa_ct_step(&c->ct_pos[i], &m->ct_pos[i], sig, sdot, r->acc[i], ts);
            } else {
                /* PID on the position with derivative on the measured position */
                v[i] = r->acc[i] + qa_pid_step(&c->pid_pos[i], &m->pid_pos[i], r->pos[i], s[i],
                                               (qa_real)NAN, ts) + c->pid_pos[i].kd * r->vel[i];
            }
        }
        /* u_z = v_z + g; CT keeps the ψ = 0 restriction of [60], PID uses the measured ψ */
        qa_thrust_from_uz(&c->outer_loop.z, v[2] + c->plant.g, s[QA_S_THETA], s[QA_S_PHI], &zo);
        uxy[0] = v[0]; uxy[1] = v[1];
        qa_xy_angles_saturated(&c->outer_loop.xy, uxy, zo.u_z_applied, (c->outer == QA_OUTER_CT) ? QA_R(0.0) : psi, &xo);
    }
    u->thrust = zo.thrust_n;
    u->u[0] = xo.u_applied[0]; u->u[1] = xo.u_applied[1]; u->u[2] = zo.u_z_applied;
    u->eta_ref[0] = r->yaw; u->eta_ref[1] = xo.theta_ref; u->eta_ref[2] = xo.phi_ref;
    u->sat_thrust = zo.saturated; u->sat_angle = xo.saturated;
}

static void attitude_step(const qa_sim_config *c, sim_memory *m, const qa_real *s, sim_controls *u)
{
    qa_real ts = c->outer_loop.period_s;
    int i;
    u->sat_torque = 0;
    for (i = 0; i < 3; i++) {
        qa_real e = s[QA_S_PSI + i] - u->eta_ref[i], limit;
        if (i == 0) e = qa_wrap_pi(e);
        u->e_att[i] = e;
        if (c->attitude == QA_ATT_ADRC) {
            u->tau[i] = qa_adrc_attitude(&c->att[i], e, m->obs_att[i].x[1], m->obs_att[i].x[2]);
        } else {
            qa_real d_ref = u->eta_ref[i] - m->eta_ref_prev[i], ref_rate = QA_R(0.0);
            if (i == 0) d_ref = qa_wrap_pi(d_ref);
            if (m->started) ref_rate = d_ref / ts;
            if (c->attitude == QA_ATT_CT) {
                qa_real edot = (c->ct_rate_source == QA_RATE_RED) ? qa_red_step(&m->red_att[i], e, ts)
                                                                  : s[QA_S_DPSI + i] - ref_rate;
                u->tau[i] = qa_ct_step(&c->ct_att[i], &m->ct_att[i], e, edot, 0, ts);
            } else {
                u->tau[i] = qa_pid_attitude(&c->pid_att[i], &m->pid_att[i], e, s[QA_S_DPSI + i] - ref_rate, ts);
            }
        }
        /* each law clamps |τ| to its own limit: at the limit is saturated */
        limit = c->attitude == QA_ATT_ADRC ? c->att[i].tau_max
              : c->attitude == QA_ATT_CT ? c->ct_att[i].out_max : c->pid_att[i].rate.out_limit;
        if (QA_FABS(u->tau[i]) >= limit) u->sat_torque = 1;
    }
}

static void update_observers(const qa_sim_config *c, sim_memory *m, const sim_controls *u)
{
    int i;
    for (i = 0; i < 3; i++) {
        if (c->attitude == QA_ATT_ADRC) qa_gpio_step(&m->obs_att[i], u->e_att[i], u->tau[i]);
        m->eta_ref_prev[i] = u->eta_ref[i];
    }
    m->started = 1;
}

static void log_row(const qa_sim_config *c, const sim_memory *m, qa_real t, const qa_real *s,
                    const qa_ref_sample *r, const sim_controls *u, qa_real *out, int capacity, int row)
{
    qa_real xi[QA_CH_N];
    qa_real v[QA_SIG_COUNT];
    const qa_real nan = (qa_real)NAN;
    int i;
    qa_paper_plant_xi(&c->plant, t, s, xi);
    v[QA_SIG_T] = t;
    for (i = 0; i < QA_STATE_N; i++) v[QA_SIG_X + i] = s[i];
    for (i = 0; i < 3; i++) {
        v[QA_SIG_X_REF + i] = r->pos[i];
        v[QA_SIG_VX_REF + i] = r->vel[i];
        v[QA_SIG_AX_REF + i] = r->acc[i];
        v[QA_SIG_PSI_REF + i] = u->eta_ref[i];
        v[QA_SIG_TAU_PSI + i] = u->tau[i];
        v[QA_SIG_UX + i] = u->u[i];
        v[QA_SIG_X_HAT + i] = (c->outer == QA_OUTER_ADRC) ? m->outer_out.pos_hat[i] : nan;
        v[QA_SIG_VX_HAT + i] = (c->outer == QA_OUTER_ADRC) ? m->outer_out.vel_hat[i] : nan;
        v[QA_SIG_XI_X_HAT + i] = (c->outer == QA_OUTER_ADRC) ? m->outer_out.xi_hat[i] : nan;
        v[QA_SIG_EPSI_HAT + i] = (c->attitude == QA_ATT_ADRC) ? m->obs_att[i].x[0] : nan;
        v[QA_SIG_DEPSI_HAT + i] = (c->attitude == QA_ATT_ADRC) ? m->obs_att[i].x[1] : nan;
        v[QA_SIG_XI_PSI_HAT + i] = (c->attitude == QA_ATT_ADRC) ? m->obs_att[i].x[2] : nan;
    }
    for (i = 0; i < QA_CH_N; i++) v[QA_SIG_XI_X + i] = xi[i];
    v[QA_SIG_THRUST] = u->thrust;
    v[QA_SIG_SAT_THRUST] = (qa_real)u->sat_thrust;
    v[QA_SIG_SAT_ANGLE] = (qa_real)u->sat_angle;
    for (i = 0; i < QA_SIG_COUNT; i++) out[(long)i * capacity + row] = v[i];
}

static int state_ok(const qa_real *s)
{
    int i;
    for (i = 0; i < QA_STATE_N; i++)
        if (!qa_isfinite(s[i]) || QA_FABS(s[i]) > QA_R(1e6)) return 0;
    return 1;
}

int qa_sim_run(const qa_sim_config *c, qa_real *out, int capacity, qa_sim_summary *sum)
{
    sim_memory m;
    qa_real s[QA_STATE_N];
    qa_real acc_e2 = 0, acc_o2 = 0, acc_f2 = 0, acc_t2 = 0;
    long n_steps, n_sub, k, j, n_stat = 0;
    int i, row = 0, st;
    if (!sum) return QA_ERR_NULL;
    sum->samples = 0; sum->steps = 0; sum->diverged = 0; sum->diverged_at_s = 0;
    sum->position_error_rms_m = 0; sum->max_position_error_m = 0; sum->orientation_error_rms_rad = 0;
    sum->thrust_rms_n = 0; sum->torque_rms = 0; sum->thrust_saturated_steps = 0; sum->angle_saturated_steps = 0;
    sum->torque_saturated_steps = 0;
    st = qa_sim_check(c);
    sum->status = st;
    if (st != QA_OK) return st;
    if (out && capacity < qa_sim_rows(c)) { sum->status = QA_ERR_CAPACITY; return QA_ERR_CAPACITY; }
    n_steps = qa_multiple_of(c->duration_s, c->outer_loop.period_s);
    n_sub = qa_multiple_of(c->outer_loop.period_s, c->dt_s);
    for (i = 0; i < QA_STATE_N; i++) s[i] = c->x0[i];
    init_memory(c, &m);
    for (k = 0; k <= n_steps; k++) {
        qa_real t = (qa_real)k * c->outer_loop.period_s;
        qa_ref_sample r;
        sim_controls u;
        qa_reference_eval(&c->reference, t, &r);
        outer_step(c, &m, s, &r, &u);
        attitude_step(c, &m, s, &u);
        if (out && k % c->log_every == 0) log_row(c, &m, t, s, &r, &u, out, capacity, row++);
        if (t >= c->transient_s - QA_R(1e-9)) {
            qa_real e2 = 0, o2 = 0, t2 = 0;
            for (i = 0; i < 3; i++) {
                qa_real e = s[i] - r.pos[i];
                e2 += e * e; o2 += u.e_att[i] * u.e_att[i]; t2 += u.tau[i] * u.tau[i];
            }
            acc_e2 += e2; acc_o2 += o2; acc_f2 += u.thrust * u.thrust; acc_t2 += t2;
            if (QA_SQRT(e2) > sum->max_position_error_m) sum->max_position_error_m = QA_SQRT(e2);
            n_stat++;
        }
        sum->thrust_saturated_steps += u.sat_thrust;
        sum->angle_saturated_steps += u.sat_angle;
        sum->torque_saturated_steps += u.sat_torque;
        if (k == n_steps) break;
        update_observers(c, &m, &u);
        for (j = 0; j < n_sub; j++)
            qa_paper_plant_step(&c->plant, t + (qa_real)j * c->dt_s, s, u.thrust, u.tau, c->dt_s, c->integrator);
        sum->steps++;
        if (!state_ok(s)) { sum->diverged = 1; sum->diverged_at_s = t + c->outer_loop.period_s; break; }
    }
    sum->samples = row;
    if (n_stat > 0) {
        sum->position_error_rms_m = QA_SQRT(acc_e2 / (qa_real)n_stat);
        sum->orientation_error_rms_rad = QA_SQRT(acc_o2 / (qa_real)n_stat);
        sum->thrust_rms_n = QA_SQRT(acc_f2 / (qa_real)n_stat);
        sum->torque_rms = QA_SQRT(acc_t2 / (qa_real)n_stat);
    }
    return QA_OK;
}

int qa_sim_run_batch(const qa_sim_config *c, int n, qa_real *out, int capacity, qa_sim_summary *sums)
{
    int i, worst = QA_OK;
    if (!c || !sums) return QA_ERR_NULL;
    if (n < 0) return QA_ERR_PARAM;
    for (i = 0; i < n; i++) {
        int st = qa_sim_run(&c[i], out ? out + (long)i * QA_SIG_COUNT * capacity : 0, capacity, &sums[i]);
        if (st != QA_OK && worst == QA_OK) worst = st;
    }
    return worst;
}
