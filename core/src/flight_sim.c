/* Flight experiment in silico: the whole chain of flight_sim.h in one call. */
#include "quadadrc/flight_sim.h"

static const char *const fs_names[QA_FS_COUNT] = {
    "t_s",
    "x_m", "y_m", "z_m", "psi_rad", "theta_rad", "phi_rad",
    "vx_mps", "vy_mps", "vz_mps",
    "p_radps", "q_radps", "r_radps",
    "x_meas_m", "y_meas_m", "z_meas_m",
    "psi_meas_rad", "theta_meas_rad", "phi_meas_rad",
    "mocap_fresh",
    "x_ref_m", "y_ref_m", "z_ref_m",
    "vx_ref_mps", "vy_ref_mps", "vz_ref_mps",
    "ax_ref_mps2", "ay_ref_mps2", "az_ref_mps2",
    "psi_ref_rad", "theta_ref_rad", "phi_ref_rad",
    "yaw_rate_cmd_radps", "thrust_n",
    "u_x_mps2", "u_y_mps2", "u_z_mps2",
    "x_hat_m", "y_hat_m", "z_hat_m",
    "vx_hat_mps", "vy_hat_mps", "vz_hat_mps",
    "xi_x_hat_mps2", "xi_y_hat_mps2", "xi_z_hat_mps2",
    "rc_roll_sent_us", "rc_pitch_sent_us", "rc_throttle_sent_us", "rc_yaw_sent_us",
    "rc_roll_recv_us", "rc_pitch_recv_us", "rc_throttle_recv_us", "rc_yaw_recv_us",
    "rc_age_s",
    "motor_0", "motor_1", "motor_2", "motor_3",
    "thrust_true_n",
    "wind_x_mps", "wind_y_mps", "wind_z_mps",
    "link_lost",
    "thrust_saturated", "angle_saturated",
    "pose_age_s"
};

const char *qa_flight_signal_name(int sig)
{
    if (sig < 0 || sig >= QA_FS_COUNT) return 0;
    return fs_names[sig];
}

/* qa_multiple_of, with runs beyond 2e9 steps refused as not a multiple (QA_ERR_DT) */
static long fs_multiple(qa_real a, qa_real b)
{
    long n = qa_multiple_of(a, b);
    return (n > 2000000000L) ? -1 : n;
}

int qa_flight_thrust_map_from_plant(const qa_rigid_params *body, const qa_bf_params *bf,
                                    qa_stick_map *sticks)
{
    qa_real span, wa, wb;
    if (!body || !bf || !sticks) return QA_ERR_NULL;
    if (!qa_isfinite(body->k_thrust) || !qa_isfinite(body->omega_min_rad_s) ||
        !qa_isfinite(body->omega_max_rad_s) || !qa_isfinite(bf->motor_idle) || !qa_isfinite(bf->motor_max))
        return QA_ERR_NONFINITE;
    span = body->omega_max_rad_s - body->omega_min_rad_s;
    wa = body->omega_min_rad_s + span * bf->motor_idle;           /* ω at throttle 0 */
    wb = span * (bf->motor_max - bf->motor_idle);                 /* dω / dthrottle */
    if (!(body->k_thrust > 0) || !(span > 0) || !(wb > 0) || wa < 0) return QA_ERR_PARAM;
    sticks->thrust_table_len = 0;
    sticks->thrust_gamma = QA_R(2.0);
    sticks->thrust_offset = wa / (wa + wb);
    sticks->thrust_max_n = QA_R(4.0) * body->k_thrust * (wa + wb) * (wa + wb);
    return qa_stick_map_validate(sticks);
}

int qa_flight_config_default(qa_flight_config *c)
{
    int i, st;
    qa_real lam[QA_GPIO_MAX_N] = { 0 };
    if (!c) return QA_ERR_NULL;
    if ((st = qa_rigid_params_default(&c->body)) != QA_OK) return st;
    c->body_method = QA_RIGID_RK4;
    c->pos0_m[0] = QA_R(0.0); c->pos0_m[1] = QA_R(0.0); c->pos0_m[2] = QA_R(0.05); /* §8 start */
    c->yaw0_rad = QA_R(0.0);
    c->ground_enabled = 1;
    c->ground_z_m = QA_R(0.05);
    qa_wind_params_default(&c->wind);
    c->wind.fan_enabled = 0;
    qa_bf_params_default(&c->bf);
    if ((st = qa_flight_thrust_map_from_plant(&c->body, &c->bf, &c->bf.sticks)) != QA_OK) return st;
    qa_mocap_params_default(&c->mocap);
    qa_link_params_default(&c->link);
    c->reference.count = 1;
    {
        qa_ref_segment *s = &c->reference.seg[0];
        qa_ref_segment zero = { 0 };
        *s = zero;
        s->kind = QA_REF_HOLD;
        for (i = 0; i < 3; i++) s->p0[i] = c->pos0_m[i];
    }
    c->outer_loop.period_s = QA_R(0.005);                 /* §8: 5 ms */
    c->duration_s = QA_R(50.0);                      /* §8 timeline */
    c->transient_s = QA_R(0.0);
    c->log_every = 1;
    c->outer_loop.z.mass_kg = QA_R(0.45);                       /* §8 */
    c->outer_loop.z.k1z = QA_R(6.0);
    c->outer_loop.z.k0z = QA_R(9.0);
    /* thrust the link can carry: from throttle 0 to 80 % of full (headroom for the mixer) */
    c->outer_loop.z.thrust_min_n = qa_stick_us_to_thrust(&c->bf.sticks, c->bf.sticks.min_check_us, 0);
    c->outer_loop.z.thrust_max_n = QA_R(0.8) * qa_stick_us_to_thrust(&c->bf.sticks, c->bf.sticks.us_max, 0);
    c->outer_loop.z.tilt_cos_min = QA_R(0.5);
    for (i = 0; i < 2; i++) { c->outer_loop.xy.k1[i] = QA_R(3.0); c->outer_loop.xy.k0[i] = QA_R(2.25); }
    c->outer_loop.xy.angle_max_rad = QA_R(0.35);
    c->outer_loop.xy.u_z_min = QA_R(1.0);
    c->outer_loop.observer_method = QA_DISC_RK4;                /* §8: ode4 */
    if ((st = qa_gpio_gains_hurwitz(1, QA_R(4.0), QA_R(35.0), QA_R(0.0), lam)) != QA_OK) return st;
    for (i = 0; i < 3; i++) {
        int j;
        c->outer_loop.obs[i].r = 1;
        for (j = 0; j < QA_GPIO_MAX_N; j++) c->outer_loop.obs[i].lambda[j] = lam[j];
    }
    c->observer_init_from_state = 1;
    c->outer_loop.k_psi = QA_R(1.0);  /* 3 limit-cycles with the default Betaflight yaw PID on this plant */
    c->outer_loop.yaw_rate_max = QA_R(1.0);
    c->outer_loop.g = QA_G;
    c->outer_loop.estimator_form = QA_FORM_PREDICTOR;   /* the paper's loop; see outer_loop.h */
    c->outer_loop.observer_input = QA_OBS_INPUT_COMMANDED;
    c->outer_loop.inner_lag_s = 0;
    c->outer_loop.pose_latency_s = 0;
    c->outer_loop.input_latency_s = 0;
    c->divergence_error_m = QA_R(20.0); /* a drone 20 m off its reference is lost */
    return QA_OK;
}

int qa_flight_check(const qa_flight_config *c)
{
    qa_rigid_params body;
    qa_bf bf;
    long n_in, n_out;
    int st;
    if (!c) return QA_ERR_NULL;
    body = c->body;
    if ((st = qa_rigid_params_init(&body)) != QA_OK) return st;
    if (c->body_method != QA_RIGID_EULER && c->body_method != QA_RIGID_RK4) return QA_ERR_METHOD;
    if (!qa_all_finite(c->pos0_m, 3) || !qa_isfinite(c->yaw0_rad) || !qa_isfinite(c->ground_z_m) ||
        !qa_isfinite(c->outer_loop.period_s) || !qa_isfinite(c->duration_s) || !qa_isfinite(c->transient_s) ||
        !qa_isfinite(c->divergence_error_m))
        return QA_ERR_NONFINITE;
    if (c->ground_enabled && c->pos0_m[2] < c->ground_z_m) return QA_ERR_PARAM;
    if ((st = qa_wind_check(&c->wind)) != QA_OK) return st;
    if ((st = qa_bf_init(&bf, &c->bf)) != QA_OK) return st;
    if ((st = qa_mocap_check(&c->mocap)) != QA_OK) return st;
    if ((st = qa_link_check(&c->link)) != QA_OK) return st;
    if ((st = qa_reference_check(&c->reference)) != QA_OK) return st;
    n_in = fs_multiple(c->outer_loop.period_s, qa_bf_dt(&bf));
    n_out = fs_multiple(c->duration_s, c->outer_loop.period_s);
    if (n_in < 1 || n_out < 1) return QA_ERR_DT;
    if (n_out > 2000000000L / n_in) return QA_ERR_PARAM;
    if (c->log_every < 1) return QA_ERR_PARAM;
    /* frames and packets in flight must fit the fixed buffers */
    if ((c->link.latency_s + c->link.jitter_s) / c->outer_loop.period_s > (qa_real)(QA_LINK_QUEUE - 2))
        return QA_ERR_CAPACITY;
    if ((st = qa_outer_check(&c->outer_loop)) != QA_OK) return st;
    /* the law's thrust range must be what the stick map can send */
    if (c->outer_loop.z.thrust_max_n > qa_stick_us_to_thrust(&c->bf.sticks, c->bf.sticks.us_max, 0) * (1 + QA_R(1e-6)))
        return QA_ERR_PARAM;
    if (!(c->outer_loop.yaw_rate_max > 0) || c->divergence_error_m < 0) return QA_ERR_PARAM;
    return QA_OK;
}

int qa_flight_rows(const qa_flight_config *c)
{
    long n;
    if (!c || c->log_every < 1) return 0;
    n = fs_multiple(c->duration_s, c->outer_loop.period_s);
    if (n < 1) return 0;
    return (int)(n / c->log_every + 1);
}

/* The whole mutable state of a run (kept off the caller's struct). */
typedef struct {
    qa_rigid_params body;
    qa_rigid_state s;
    qa_bf bf;
    qa_mocap mocap;
    qa_link link;
    qa_wind wind;
    qa_outer outer;
} fs_world;

typedef struct {
    qa_ref_sample r;
    qa_real meas_pos[3], meas_eta[3];
    qa_real meas_t_capture;        /* capture time of the held frame (NaN: none yet) */
    int fresh;
    qa_outer_output oo;            /* the shared outer loop's output this tick */
    qa_rc_channels rc_sent;
    int lost;
} fs_tick;

static void fs_log(const fs_world *w, const fs_tick *k, qa_real t,
                   const qa_real eta[3], const qa_link_packet *held, const qa_bf_output *bo,
                   const qa_real air[3], qa_real *out, int capacity, int row)
{
    qa_real v[QA_FS_COUNT];
    int i;
    v[QA_FS_T] = t;
    for (i = 0; i < 3; i++) {
        v[QA_FS_X + i] = w->s.pos_m[i];
        v[QA_FS_PSI + i] = eta[i];
        v[QA_FS_VX + i] = w->s.vel_m_s[i];
        v[QA_FS_P + i] = w->s.rates_rad_s[i];
        v[QA_FS_X_MEAS + i] = k->meas_pos[i];
        v[QA_FS_PSI_MEAS + i] = k->meas_eta[i];
        v[QA_FS_X_REF + i] = k->r.pos[i];
        v[QA_FS_VX_REF + i] = k->r.vel[i];
        v[QA_FS_AX_REF + i] = k->r.acc[i];
        v[QA_FS_X_HAT + i] = k->oo.pos_hat[i];
        v[QA_FS_VX_HAT + i] = k->oo.vel_hat[i];
        v[QA_FS_XI_X_HAT + i] = k->oo.xi_hat[i];
        v[QA_FS_WIND_X + i] = air[i];
    }
    v[QA_FS_MOCAP_FRESH] = (qa_real)k->fresh;
    v[QA_FS_PSI_REF] = k->r.yaw;
    v[QA_FS_THETA_REF] = k->oo.theta_ref;
    v[QA_FS_PHI_REF] = k->oo.phi_ref;
    v[QA_FS_YAW_RATE_CMD] = k->oo.yaw_rate_cmd;
    v[QA_FS_THRUST_CMD] = k->oo.thrust_n;
    v[QA_FS_UX] = k->oo.u[0];
    v[QA_FS_UY] = k->oo.u[1];
    v[QA_FS_UZ] = k->oo.u[2];
    v[QA_FS_RC_ROLL_SENT] = k->rc_sent.roll_us;
    v[QA_FS_RC_PITCH_SENT] = k->rc_sent.pitch_us;
    v[QA_FS_RC_THROTTLE_SENT] = k->rc_sent.throttle_us;
    v[QA_FS_RC_YAW_SENT] = k->rc_sent.yaw_us;
    for (i = 0; i < 4; i++) {
        v[QA_FS_RC_ROLL_RECV + i] = held->v[i];
        v[QA_FS_MOTOR0 + i] = bo->motor[i];
    }
    v[QA_FS_RC_AGE] = t - held->t_sent_s; /* NaN before the first packet */
    {
        qa_real f = 0;
        for (i = 0; i < 4; i++) f += w->s.omega_rad_s[i] * w->s.omega_rad_s[i];
        v[QA_FS_THRUST_TRUE] = w->body.k_thrust * f;
    }
    v[QA_FS_LINK_LOST] = (qa_real)k->lost;
    v[QA_FS_SAT_THRUST] = (qa_real)k->oo.sat_thrust;
    v[QA_FS_SAT_ANGLE] = (qa_real)k->oo.sat_angle;
    v[QA_FS_POSE_AGE] = t - k->meas_t_capture; /* NaN before the first frame */
    for (i = 0; i < QA_FS_COUNT; i++) out[(long)i * capacity + row] = v[i];
}

/* link payload order = qa_rc_channels order (AETR: roll, pitch, throttle, yaw) */
static void rc_to_array(const qa_rc_channels *rc, qa_real v[QA_LINK_WIDTH])
{
    v[0] = rc->roll_us; v[1] = rc->pitch_us; v[2] = rc->throttle_us; v[3] = rc->yaw_us;
}

static void outer_tick(const qa_flight_config *c, fs_world *w, qa_real t, fs_tick *k)
{
    qa_mocap_frame f;
    qa_real pose[6], v[QA_LINK_WIDTH];
    qa_stick_setpoint sp;
    int i;
    qa_reference_eval(&c->reference, t, &k->r);
    k->fresh = qa_mocap_read(&w->mocap, t, &f);
    if (f.index >= 0) {
        for (i = 0; i < 3; i++) { k->meas_pos[i] = f.pos_m[i]; k->meas_eta[i] = f.eta_rad[i]; }
        k->meas_t_capture = f.t_capture_s;
    } /* else: no frame yet, keep the initial pose set by the caller */
    /* the shared outer loop: laws on this instant's estimates, then the observers advance
     * (correction only with a new frame, prediction otherwise) */
    for (i = 0; i < 3; i++) { pose[i] = k->meas_pos[i]; pose[3 + i] = k->meas_eta[i]; }
    qa_outer_step(&w->outer, pose, k->fresh, &k->r, &k->oo);
    sp.roll_rad = k->oo.phi_ref;
    sp.pitch_rad = k->oo.theta_ref;
    sp.yaw_rate_rad_s = k->oo.yaw_rate_cmd;
    sp.thrust_n = k->oo.thrust_n;
    (void)qa_stick_map_to_rc(&c->bf.sticks, &sp, &k->rc_sent);
    rc_to_array(&k->rc_sent, v);
    k->lost = !qa_link_send(&w->link, t, v);
}

/* finiteness is qa_rigid_step's own check (it fails on a non-finite state): only the
 * 10 km bound is left here */
static int fs_state_ok(const qa_rigid_state *s)
{
    int i;
    for (i = 0; i < 3; i++)
        if (QA_FABS(s->pos_m[i]) > QA_R(1e4)) return 0;
    return 1;
}

static void summary_zero(qa_flight_summary *s)
{
    qa_flight_summary z = { 0 };
    *s = z;
}

int qa_flight_run(const qa_flight_config *c, qa_real *out, int capacity, qa_flight_summary *sum)
{
    fs_world w;
    fs_tick k;
    qa_bf_output bo;
    qa_bf_measurement bm;
    qa_link_packet held;
    qa_real dt, initial[QA_LINK_WIDTH], air[3], eta[3];
    qa_real acc_e2 = 0, acc_y2 = 0, acc_f2 = 0;
    long n_in, n_out, J, n_total, n_stat = 0;
    int i, st, row = 0, sat_run = 0, sat_run_max = 0, tick;
    if (!sum) return QA_ERR_NULL;
    summary_zero(sum);
    st = qa_flight_check(c);
    sum->status = st;
    if (st != QA_OK) return st;
    if (out && capacity < qa_flight_rows(c)) { sum->status = QA_ERR_CAPACITY; return QA_ERR_CAPACITY; }

    /* set up (each init was validated by qa_flight_check) */
    w.body = c->body;
    qa_rigid_params_init(&w.body);
    qa_rigid_state_init(&w.body, &w.s, c->pos0_m, c->yaw0_rad);
    qa_bf_init(&w.bf, &c->bf);
    dt = qa_bf_dt(&w.bf);
    qa_mocap_init(&w.mocap, &c->mocap);
    initial[0] = c->bf.sticks.us_mid; initial[1] = c->bf.sticks.us_mid;
    initial[2] = c->bf.sticks.us_min; initial[3] = c->bf.sticks.us_mid;
    qa_link_init(&w.link, &c->link, initial);
    qa_wind_init(&w.wind, &c->wind);
    {
        qa_real zero[3] = { 0 };
        qa_outer_init(&w.outer, &c->outer_loop, c->pos0_m, zero);
        if (!c->observer_init_from_state) {
            qa_real x0[QA_GPIO_MAX_N] = { 0 };
            for (i = 0; i < 3; i++) qa_gpio_set_state(&w.outer.obs[i], x0);
        }
    }
    n_in = fs_multiple(c->outer_loop.period_s, dt);
    n_out = fs_multiple(c->duration_s, c->outer_loop.period_s);
    n_total = n_in * n_out;
    {
        fs_tick zero = { 0 };
        k = zero;
    }
    for (i = 0; i < 3; i++) k.meas_pos[i] = c->pos0_m[i];
    k.meas_t_capture = (qa_real)NAN;
    k.meas_eta[0] = c->yaw0_rad; k.meas_eta[1] = QA_R(0.0); k.meas_eta[2] = QA_R(0.0);
    for (i = 0; i < 4; i++) bo.motor[i] = c->bf.motor_idle;

    for (J = 0; J <= n_total; J++) {
        qa_real t = (qa_real)J * dt;
        tick = (J % n_in) == 0;
        qa_quat_to_eta(w.s.quat, eta);
        /* 1. motion capture */
        (void)qa_mocap_capture(&w.mocap, t, w.s.pos_m, eta);
        /* 2. outer loop */
        if (tick) {
            outer_tick(c, &w, t, &k);
            sum->mocap_fresh_ticks += k.fresh;
        }
        /* 3. receiver */
        (void)qa_link_poll(&w.link, t, &held);
        qa_wind_eval(&w.wind, w.s.pos_m, air);
        /* 4. log and statistics */
        if (tick) {
            long kk = J / n_in;
            qa_real e2 = 0;
            for (i = 0; i < 3; i++) {
                qa_real e = w.s.pos_m[i] - k.r.pos[i];
                e2 += e * e;
            }
            if (c->divergence_error_m > 0 && e2 > c->divergence_error_m * c->divergence_error_m) {
                sum->diverged = 1; /* lost: the drone is far from its reference */
                sum->diverged_at_s = t;
                if (out && kk % c->log_every == 0) fs_log(&w, &k, t, eta, &held, &bo, air, out, capacity, row++);
                break;
            }
            if (t >= c->transient_s - QA_R(1e-9)) {
                qa_real ey;
                ey = qa_wrap_pi(eta[0] - k.r.yaw);
                acc_e2 += e2; acc_y2 += ey * ey; acc_f2 += k.oo.thrust_n * k.oo.thrust_n;
                if (QA_SQRT(e2) > sum->max_position_error_m) {
                    sum->max_position_error_m = QA_SQRT(e2);
                    sum->max_position_error_at_s = t;
                }
                n_stat++;
            }
            sum->thrust_saturated_steps += k.oo.sat_thrust;
            sum->angle_saturated_steps += k.oo.sat_angle;
            sat_run = k.oo.sat_thrust ? sat_run + 1 : 0;
            if (sat_run > sat_run_max) sat_run_max = sat_run;
            if (out && kk % c->log_every == 0) fs_log(&w, &k, t, eta, &held, &bo, air, out, capacity, row++);
            if (J == n_total) break;
            sum->steps++;
        }
        /* 5. flight controller, plant */
        bm.roll_rad = eta[2];
        bm.pitch_rad = eta[1];
        for (i = 0; i < 3; i++) bm.gyro_rad_s[i] = w.s.rates_rad_s[i];
        {
            qa_rc_channels rc;
            rc.roll_us = held.v[0]; rc.pitch_us = held.v[1]; rc.throttle_us = held.v[2]; rc.yaw_us = held.v[3];
            (void)qa_bf_step(&w.bf, &rc, &bm, &bo);
            if (bo.flags & (QA_BF_MIX_SATURATED | QA_BF_PIDSUM_LIMITED)) sum->torque_saturated_steps++;
        }
        st = qa_rigid_step(&w.body, &w.s, bo.motor, air, dt, c->body_method);
        qa_wind_advance(&w.wind, dt);
        sum->inner_steps++;
        if (c->ground_enabled) (void)qa_rigid_ground_contact(&w.s, c->ground_z_m, 0);
        if (st != QA_OK || !fs_state_ok(&w.s)) {
            sum->diverged = 1;
            sum->diverged_at_s = t + dt;
            break;
        }
    }
    sum->samples = row;
    if (n_stat > 0) {
        sum->position_error_rms_m = QA_SQRT(acc_e2 / (qa_real)n_stat);
        sum->yaw_error_rms_rad = QA_SQRT(acc_y2 / (qa_real)n_stat);
        sum->thrust_rms_n = QA_SQRT(acc_f2 / (qa_real)n_stat);
    }
    sum->longest_thrust_saturation_s = (qa_real)sat_run_max * c->outer_loop.period_s;
    sum->mocap_captured = w.mocap.captured;
    sum->mocap_dropped = w.mocap.dropped;
    sum->link_sent = w.link.sent;
    sum->link_lost = w.link.lost;
    return QA_OK;
}
