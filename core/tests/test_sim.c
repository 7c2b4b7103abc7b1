/* Tests of the paper-model closed-loop stepper (sim.c): configuration errors with their
 * codes, the logged row count, hover at the hover point for every law and integrator,
 * the summary statistics recomputed from the logged signals, batch = single runs,
 * divergence detection and the observers' initial state. */
#include <string.h>
#include "quadadrc/sim.h"
#include "qa_test.h"

#define TS 0.005
#define DURATION 2.0
#define ROWS 401                   /* DURATION / TS + 1 */
#define MASS 1.0

static qa_real logbuf[QA_SIG_COUNT * ROWS];
static qa_real logbuf2[QA_SIG_COUNT * ROWS];

/* §7 defaults (paper model, m = 1 kg), shortened to 2 s at Ts = 5 ms, dt = 1 ms, sampled
 * observers; hold at (0, 0, 1) from rest there, no disturbance but gravity */
static void base(qa_sim_config *c)
{
    int i;
    memset(c, 0, sizeof *c);
    c->plant.mass_kg = (qa_real)MASS;
    c->plant.ixx = QA_R(0.0142); c->plant.iyy = QA_R(0.0142); c->plant.izz = QA_R(0.0071);
    c->plant.g = QA_G;
    c->plant.gyroscopic = 1;
    c->reference.count = 1;
    c->reference.seg[0].kind = QA_REF_HOLD;
    c->reference.seg[0].p0[2] = QA_R(1.0);
    c->x0[QA_S_Z] = QA_R(1.0);
    c->dt_s = QA_R(0.001);
    c->duration_s = (qa_real)DURATION;
    c->integrator = QA_INT_EULER;
    c->transient_s = QA_R(0.5);
    c->log_every = 1;
    c->outer = QA_OUTER_ADRC;
    c->attitude = QA_ATT_ADRC;
    c->outer_loop.period_s = (qa_real)TS;
    c->outer_loop.observer_method = QA_DISC_SAMPLED;
    for (i = 0; i < 3; i++) {
        c->outer_loop.obs[i].r = 1;
        (void)qa_gpio_gains_hurwitz(1, QA_R(1.0), i == 2 ? QA_R(30.0) : QA_R(20.0), 0, c->outer_loop.obs[i].lambda);
        c->obs_att[i].r = 1;
        (void)qa_gpio_gains_hurwitz(1, QA_R(1.0), QA_R(60.0), 0, c->obs_att[i].lambda);
        c->att[i].k0 = QA_R(400.0); c->att[i].k1 = QA_R(40.0); c->att[i].tau_max = QA_R(200.0);
        (void)qa_ct_gains_from_L(QA_R(1.0), &c->ct_pos[i]);
        c->ct_pos[i].nu_max = QA_R(10.0); c->ct_pos[i].out_max = QA_R(30.0);
        (void)qa_ct_gains_from_L(QA_R(20.0), &c->ct_att[i]);
        c->ct_att[i].nu_max = QA_R(100.0); c->ct_att[i].out_max = QA_R(200.0);
        c->pid_pos[i].kp = QA_R(4.0); c->pid_pos[i].ki = QA_R(1.0); c->pid_pos[i].kd = QA_R(4.0);
        c->pid_pos[i].i_limit = QA_R(2.0); c->pid_pos[i].out_limit = QA_R(20.0); c->pid_pos[i].d_cutoff_hz = QA_R(20.0);
        c->pid_att[i].kp_angle = QA_R(20.0); c->pid_att[i].rate_max = QA_R(10.0);
        c->pid_att[i].rate.kp = QA_R(40.0); c->pid_att[i].rate.ki = QA_R(20.0); c->pid_att[i].rate.kd = 0;
        c->pid_att[i].rate.i_limit = QA_R(20.0); c->pid_att[i].rate.out_limit = QA_R(200.0);
    }
    c->outer_loop.z.mass_kg = (qa_real)MASS; c->outer_loop.z.k0z = QA_R(9.0); c->outer_loop.z.k1z = QA_R(6.0);
    c->outer_loop.z.thrust_min_n = 0; c->outer_loop.z.thrust_max_n = QA_R(30.0); c->outer_loop.z.tilt_cos_min = QA_R(0.5);
    c->outer_loop.xy.k0[0] = c->outer_loop.xy.k0[1] = QA_R(4.0);
    c->outer_loop.xy.k1[0] = c->outer_loop.xy.k1[1] = QA_R(4.0);
    c->outer_loop.xy.angle_max_rad = QA_R(0.5); c->outer_loop.xy.u_z_min = QA_R(1.0);
    c->outer_loop.g = QA_G;
    c->observer_init_from_state = 1;
    c->ct_rate_source = QA_RATE_TRUE;
    c->red_L_pos = QA_R(1.0); c->red_L_att = QA_R(20.0);
}

/* §7 scenario pieces: Lissajous reference, disturbances, initial offset */
static void paper_like(qa_sim_config *c)
{
    int i;
    base(c);
    c->reference.seg[0].kind = QA_REF_LISSAJOUS;
    c->reference.seg[0].amp[0] = QA_R(1.0); c->reference.seg[0].freq[0] = QA_R(0.3);
    c->reference.seg[0].amp[1] = QA_R(1.0); c->reference.seg[0].freq[1] = QA_R(0.6);
    c->reference.seg[0].amp[2] = QA_R(0.5); c->reference.seg[0].freq[2] = QA_R(0.3); c->reference.seg[0].offset[2] = QA_R(1.0);
    c->reference.seg[0].yaw_amp = QA_R(0.3); c->reference.seg[0].yaw_freq = QA_R(0.5);
    for (i = 0; i < 3; i++) c->plant.dist[i].drag = QA_R(0.1);
    c->plant.dist[QA_CH_X].amp[0] = QA_R(0.2); c->plant.dist[QA_CH_X].freq[0] = QA_R(0.5);
    c->plant.dist[QA_CH_Y].amp[0] = QA_R(0.2); c->plant.dist[QA_CH_Y].freq[0] = QA_R(0.5);
    c->plant.dist[QA_CH_Y].phase[0] = QA_R(1.5707963267948966);
    c->plant.dist[QA_CH_Z].amp[0] = QA_R(0.1); c->plant.dist[QA_CH_Z].freq[0] = QA_R(1.0);
    for (i = 3; i < 6; i++) { c->plant.dist[i].amp[0] = QA_R(0.1); c->plant.dist[i].freq[0] = QA_R(1.0); }
    c->x0[QA_S_X] = QA_R(0.2); c->x0[QA_S_Y] = QA_R(-0.2); c->x0[QA_S_Z] = 0;
    /* limits low enough that both saturation counters count at the start */
    c->outer_loop.z.thrust_max_n = QA_R(12.0);   /* ADRC asks 18.8 N at t = 0, PID 13.8 N */
    c->outer_loop.xy.angle_max_rad = QA_R(0.05);
    for (i = 0; i < 3; i++) {   /* and the torque limit of each attitude law */
        c->att[i].tau_max = QA_R(4.0); c->ct_att[i].out_max = QA_R(4.0); c->pid_att[i].rate.out_limit = QA_R(4.0);
    }
}

#define EXPECT(mutation, code) do { qa_sim_config c_; base(&c_); mutation; \
    CHECK(qa_sim_check(&c_) == (code)); } while (0)

static void test_check_codes(void)
{
    qa_sim_config c;
    qa_sim_summary s;
    base(&c);
    CHECK(qa_sim_check(&c) == QA_OK);
    CHECK(qa_sim_check(NULL) == QA_ERR_NULL);
    EXPECT(c_.plant.mass_kg = 0, QA_ERR_PARAM);
    EXPECT(c_.plant.dist[2].drag = (qa_real)NAN, QA_ERR_NONFINITE);
    EXPECT(c_.reference.count = 0, QA_ERR_PARAM);
    EXPECT(c_.reference.seg[0].kind = 9, QA_ERR_METHOD);
    EXPECT(c_.x0[QA_S_DPHI] = (qa_real)NAN, QA_ERR_NONFINITE);
    EXPECT(c_.transient_s = (qa_real)INFINITY, QA_ERR_NONFINITE);
    EXPECT(c_.dt_s = 0, QA_ERR_DT);
    EXPECT(c_.dt_s = QA_R(0.01), QA_ERR_DT);                          /* dt > Ts */
    EXPECT(c_.outer_loop.period_s = QA_R(0.0055), QA_ERR_DT);         /* not a multiple of dt */
    EXPECT(c_.duration_s = QA_R(2.0025), QA_ERR_DT);                  /* not a multiple of Ts */
    EXPECT(c_.outer_loop.period_s = 0, QA_ERR_DT);
    /* 2^25 s at 2^-7 s: 2^32 controller steps, beyond a 32-bit count */
    EXPECT((c_.outer_loop.period_s = QA_R(0.0078125), c_.dt_s = QA_R(0.0078125), c_.duration_s = QA_R(33554432.0)), QA_ERR_PARAM);
    EXPECT(c_.integrator = 2, QA_ERR_METHOD);
    EXPECT(c_.log_every = 0, QA_ERR_PARAM);
    EXPECT(c_.outer_loop.z.k0z = 0, QA_ERR_NOT_HURWITZ);
    EXPECT(c_.outer_loop.z.tilt_cos_min = QA_R(1.5), QA_ERR_PARAM);
    EXPECT(c_.outer_loop.xy.angle_max_rad = QA_R(2.0), QA_ERR_PARAM);
    EXPECT(c_.outer_loop.obs[0].r = 4, QA_ERR_ORDER);
    EXPECT(c_.outer_loop.observer_method = 4, QA_ERR_METHOD);
    EXPECT(c_.outer_loop.estimator_form = 2, QA_ERR_METHOD);
    EXPECT(c_.outer_loop.observer_input = 2, QA_ERR_METHOD);
    EXPECT(c_.outer_loop.inner_lag_s = QA_R(-0.1), QA_ERR_PARAM);
    /* k_psi and yaw_rate_max are unused by the paper model: not refused */
    EXPECT(c_.outer_loop.k_psi = QA_R(-1.0), QA_OK);
    EXPECT(c_.obs_att[1].r = 0, QA_ERR_ORDER);
    EXPECT(c_.att[2].tau_max = 0, QA_ERR_PARAM);
    /* Euler attitude observers at ωn Ts = 0.3 · 10: unstable */
    EXPECT((c_.outer_loop.observer_method = QA_DISC_EULER,
            (void)qa_gpio_gains_hurwitz(1, QA_R(1.0), QA_R(600.0), 0, c_.obs_att[0].lambda)), QA_ERR_UNSTABLE);
    EXPECT(c_.outer = 3, QA_ERR_METHOD);
    EXPECT(c_.attitude = -1, QA_ERR_METHOD);
    EXPECT((c_.outer = QA_OUTER_CT, c_.ct_rate_source = 2), QA_ERR_METHOD);
    EXPECT((c_.outer = QA_OUTER_CT, c_.red_L_pos = 0), QA_ERR_PARAM);
    EXPECT((c_.attitude = QA_ATT_CT, c_.red_L_att = (qa_real)NAN), QA_ERR_NONFINITE);
    EXPECT((c_.outer = QA_OUTER_CT, c_.ct_pos[1].k4 = c_.ct_pos[1].k3), QA_ERR_PARAM);
    EXPECT((c_.attitude = QA_ATT_CT, c_.ct_att[0].out_max = 0), QA_ERR_PARAM);
    EXPECT((c_.outer = QA_OUTER_PID, c_.pid_pos[2].out_limit = 0), QA_ERR_PARAM);
    EXPECT((c_.attitude = QA_ATT_PID, c_.pid_att[0].kp_angle = 0), QA_ERR_PARAM);
    /* a law's parameters are checked only when that law runs */
    EXPECT(c_.ct_pos[1].k4 = c_.ct_pos[1].k3, QA_OK);
    EXPECT(c_.pid_pos[2].out_limit = 0, QA_OK);
    EXPECT((c_.outer = QA_OUTER_PID, c_.outer_loop.obs[0].r = 4), QA_OK);
    /* qa_sim_run refuses the same configurations, with the code in the summary too */
    c.dt_s = 0;
    CHECK(qa_sim_run(&c, NULL, 0, &s) == QA_ERR_DT);
    CHECK(s.status == QA_ERR_DT && s.steps == 0 && s.samples == 0);
    base(&c);
    CHECK(qa_sim_run(&c, NULL, 0, NULL) == QA_ERR_NULL);
    CHECK(qa_sim_run(&c, logbuf, ROWS - 1, &s) == QA_ERR_CAPACITY);
    CHECK(s.status == QA_ERR_CAPACITY);
}

/* rows = n / log_every + 1 for the samples k = 0, log_every, … ≤ n, n = duration / Ts */
static void test_rows(void)
{
    qa_sim_config c;
    qa_sim_summary s;
    int k;
    base(&c);
    CHECK(qa_sim_rows(&c) == ROWS);
    c.log_every = 7; CHECK(qa_sim_rows(&c) == 400 / 7 + 1);
    c.log_every = 400; CHECK(qa_sim_rows(&c) == 2);
    c.log_every = 401; CHECK(qa_sim_rows(&c) == 1);
    c.log_every = 0; CHECK(qa_sim_rows(&c) == 0);
    base(&c); c.duration_s = QA_R(2.0025); CHECK(qa_sim_rows(&c) == 0);
    CHECK(qa_sim_rows(NULL) == 0);
    /* a run writes exactly that many rows, at t = k · log_every · Ts */
    base(&c);
    c.log_every = 7;
    CHECK(qa_sim_run(&c, logbuf, 58, &s) == QA_OK);
    CHECK(s.samples == 58 && s.steps == 400 && s.diverged == 0 && s.status == QA_OK);
    for (k = 0; k < 58; k++) CHECK_NEAR(logbuf[QA_SIG_T * 58 + k], 7.0 * k * TS, 1e-12);
    /* without a log, the same summary */
    {
        qa_sim_summary s2;
        CHECK(qa_sim_run(&c, NULL, 0, &s2) == QA_OK);
        CHECK(s2.steps == 400 && s2.samples == 0);
        CHECK(s2.position_error_rms_m == s.position_error_rms_m && s2.thrust_rms_n == s.thrust_rms_n);
    }
}

/* DC gain of the sampled z observer's error recursion, 1/(1 − e^(−ωn Ts))³ = 372: in single
 * precision its fixed point carries the rounding of one step (a 5-term row, about 8
 * roundings of |ẑ3| = g) amplified by it (see test_outer_loop) */
static double dc_gain_z(void)
{
    double m = 1.0 - exp(-30.0 * TS);
    return 1.0 / (m * m * m);
}

/* At rest at the reference, level, with only gravity: every law and both integrators keep
 * the drone at the hover point with F = m g and τ = 0 (ADRC to its estimates' rounding; CT
 * and PID see a zero error and give exactly their feed-forward). */
static void test_hover(void)
{
    int law, integ;
    for (law = 0; law < 3; law++)
        for (integ = 0; integ < 2; integ++) {
            qa_sim_config c;
            qa_sim_summary s;
            double max_pos = 0, max_f = 0, max_tau = 0, max_ang = 0;
            int k, i;
            base(&c);
            c.reference.seg[0].p0[0] = QA_R(0.3); c.reference.seg[0].p0[1] = QA_R(-0.2);
            c.reference.seg[0].yaw0 = QA_R(0.4);
            c.x0[QA_S_X] = QA_R(0.3); c.x0[QA_S_Y] = QA_R(-0.2); c.x0[QA_S_PSI] = QA_R(0.4);
            c.outer = law; c.attitude = law;
            c.integrator = integ;
            CHECK(qa_sim_run(&c, logbuf, ROWS, &s) == QA_OK);
            CHECK(s.samples == ROWS && s.diverged == 0);
            for (k = 0; k < ROWS; k++) {
                for (i = 0; i < 3; i++) {
                    double e = (double)logbuf[(QA_SIG_X + i) * ROWS + k] - (double)logbuf[(QA_SIG_X_REF + i) * ROWS + k];
                    if (fabs(e) > max_pos) max_pos = fabs(e);
                    if (fabs((double)logbuf[(QA_SIG_TAU_PSI + i) * ROWS + k]) > max_tau)
                        max_tau = fabs((double)logbuf[(QA_SIG_TAU_PSI + i) * ROWS + k]);
                }
                if (fabs((double)logbuf[QA_SIG_THRUST * ROWS + k] - MASS * 9.81) > max_f)
                    max_f = fabs((double)logbuf[QA_SIG_THRUST * ROWS + k] - MASS * 9.81);
                if (fabs((double)logbuf[QA_SIG_THETA * ROWS + k]) + fabs((double)logbuf[QA_SIG_PHI * ROWS + k]) > max_ang)
                    max_ang = fabs((double)logbuf[QA_SIG_THETA * ROWS + k]) + fabs((double)logbuf[QA_SIG_PHI * ROWS + k]);
            }
            printf("hover law %d integrator %d: max |q - q*| %.3g m, |F - m g| %.3g N, |tau| %.3g, |angles| %.3g\n",
                   law, integ, max_pos, max_f, max_tau, max_ang);
            if (law == QA_OUTER_ADRC) {
                /* F − m g = m δξ̂z (8 dc_gain roundings of g), the height offset δξ̂z/k0z */
                CHECK_NEAR_N(max_f / (MASS * 9.81), 0.0, 1e-12, 8.0 * dc_gain_z());
                CHECK_NEAR_N(max_pos, 0.0, 1e-12, 8.0 * dc_gain_z() * 9.81 / 9.0);
                CHECK_NEAR_N(max_tau + max_ang, 0.0, 1e-12, 64.0);
                CHECK_NEAR_N(logbuf[QA_SIG_XI_Z_HAT * ROWS + ROWS - 1], -9.81, 1e-12, 8.0 * dc_gain_z());
            } else {
                CHECK(max_pos == 0 && max_tau == 0 && max_ang == 0);
                CHECK_NEAR(max_f, 0.0, 1e-14);
            }
            CHECK_NEAR_N(s.thrust_rms_n, MASS * 9.81, 1e-12, 8.0 * dc_gain_z());
            CHECK(s.thrust_saturated_steps == 0 && s.angle_saturated_steps == 0 && s.torque_saturated_steps == 0);
        }
}

/* Every summary field recomputed from the logged signals (log_every = 1, so every
 * controller sample is a row): over the rows with t ≥ transient_s,
 *   position_error_rms = sqrt(mean ‖q − q*‖²), max_position_error = max ‖q − q*‖,
 *   orientation_error_rms = sqrt(mean ‖(wrap(ψ − ψ*), θ − θ*, φ − φ*)‖²),
 *   thrust_rms = sqrt(mean F²), torque_rms = sqrt(mean ‖τ‖²),
 * and the saturation counts (thrust, angle, torque) over all samples; for each law. */
static void test_summary_recomputed(void)
{
    int law;
    for (law = 0; law < 3; law++) {
        qa_sim_config c;
        qa_sim_summary s;
        double e2 = 0, o2 = 0, f2 = 0, t2 = 0, emax = 0;
        int k, i, n = 0, sat_f = 0, sat_a = 0, sat_t = 0;
        paper_like(&c);
        c.outer = law; c.attitude = law;
        CHECK(qa_sim_run(&c, logbuf, ROWS, &s) == QA_OK);
        CHECK(s.samples == ROWS && s.steps == ROWS - 1 && s.diverged == 0);
        for (k = 0; k < ROWS; k++) {
#define SIG(name) ((double)logbuf[(name) * ROWS + k])
            sat_f += SIG(QA_SIG_SAT_THRUST) != 0;
            sat_a += SIG(QA_SIG_SAT_ANGLE) != 0;
            {   /* some |τ_i| at the law's limit (4 rad/s² for every law here) */
                int at = 0;
                for (i = 0; i < 3; i++) at |= fabs(SIG(QA_SIG_TAU_PSI + i)) >= 4.0;
                sat_t += at;
            }
            if (SIG(QA_SIG_T) >= 0.5 - 1e-9) {
                double pe = 0, oe = 0, te = 0;
                double dpsi = SIG(QA_SIG_PSI) - SIG(QA_SIG_PSI_REF);
                dpsi = atan2(sin(dpsi), cos(dpsi));
                oe = dpsi * dpsi;
                for (i = 0; i < 3; i++) {
                    double d = SIG(QA_SIG_X + i) - SIG(QA_SIG_X_REF + i);
                    pe += d * d;
                    te += SIG(QA_SIG_TAU_PSI + i) * SIG(QA_SIG_TAU_PSI + i);
                    if (i > 0) oe += (SIG(QA_SIG_PSI + i) - SIG(QA_SIG_PSI_REF + i)) * (SIG(QA_SIG_PSI + i) - SIG(QA_SIG_PSI_REF + i));
                }
                e2 += pe; o2 += oe; t2 += te; f2 += SIG(QA_SIG_THRUST) * SIG(QA_SIG_THRUST);
                if (sqrt(pe) > emax) emax = sqrt(pe);
                n++;
            }
#undef SIG
        }
        printf("summary law %d: %d stat rows; pos rms %.6g (%.6g), max %.6g (%.6g), att rms %.6g (%.6g), F rms %.6g (%.6g), tau rms %.6g (%.6g), sat %d/%d/%d (%d/%d/%d)\n",
               law, n, (double)s.position_error_rms_m, sqrt(e2 / n), (double)s.max_position_error_m, emax,
               (double)s.orientation_error_rms_rad, sqrt(o2 / n), (double)s.thrust_rms_n, sqrt(f2 / n),
               (double)s.torque_rms, sqrt(t2 / n), s.thrust_saturated_steps, s.angle_saturated_steps,
               s.torque_saturated_steps, sat_f, sat_a, sat_t);
        CHECK(n == ROWS - 100);                 /* t = 0.5 … 2.0 s */
        /* the core sums n squares in qa_real: n roundings of the mean, half that of the root */
        CHECK_NEAR_N(s.position_error_rms_m, sqrt(e2 / n), 1e-12 * sqrt(e2 / n), 2.0 * n);
        CHECK_NEAR_N(s.max_position_error_m, emax, 1e-13, 8.0);
        CHECK_NEAR_N(s.orientation_error_rms_rad, sqrt(o2 / n), 1e-12 * sqrt(o2 / n), 2.0 * n);
        CHECK_NEAR_N(s.thrust_rms_n, sqrt(f2 / n), 1e-12 * sqrt(f2 / n), 2.0 * n);
        CHECK_NEAR_N(s.torque_rms, sqrt(t2 / n), 1e-12 * sqrt(t2 / n), 2.0 * n);
        CHECK(s.thrust_saturated_steps == sat_f && s.angle_saturated_steps == sat_a);
        CHECK(s.torque_saturated_steps == sat_t);
        CHECK(sat_f > 0 && sat_a > 0 && sat_t > 0);   /* the limits of paper_like are reached */
        CHECK(s.position_error_rms_m > 0 && s.orientation_error_rms_rad > 0);
    }
}

/* qa_sim_run_batch = qa_sim_run per configuration, logs and summaries bit for bit */
static void test_batch_equals_single(void)
{
    static qa_sim_config cs[3];
    qa_sim_summary sb[3], s1;
    int law, i;
    for (law = 0; law < 3; law++) { paper_like(&cs[law]); cs[law].outer = law; cs[law].attitude = law; }
    CHECK(qa_sim_run_batch(cs, 3, NULL, 0, sb) == QA_OK);
    for (law = 0; law < 3; law++) {
        CHECK(qa_sim_run(&cs[law], logbuf, ROWS, &s1) == QA_OK);
        CHECK(sb[law].position_error_rms_m == s1.position_error_rms_m && sb[law].torque_rms == s1.torque_rms &&
              sb[law].max_position_error_m == s1.max_position_error_m && sb[law].steps == s1.steps &&
              sb[law].thrust_saturated_steps == s1.thrust_saturated_steps &&
              sb[law].torque_saturated_steps == s1.torque_saturated_steps);
    }
    /* with a log: the single run of the last configuration again */
    CHECK(qa_sim_run_batch(&cs[2], 1, logbuf2, ROWS, sb) == QA_OK);
    {
        int same = 1;
        for (i = 0; i < QA_SIG_COUNT * ROWS; i++)
            same &= (logbuf[i] == logbuf2[i]) || (logbuf[i] != logbuf[i] && logbuf2[i] != logbuf2[i]);
        CHECK(same);
    }
    /* one bad configuration: its own status, the others still run */
    cs[1].dt_s = 0;
    CHECK(qa_sim_run_batch(cs, 3, NULL, 0, sb) == QA_ERR_DT);
    CHECK(sb[0].status == QA_OK && sb[1].status == QA_ERR_DT && sb[2].status == QA_OK && sb[2].steps == ROWS - 1);
    CHECK(qa_sim_run_batch(cs, -1, NULL, 0, sb) == QA_ERR_PARAM);
    CHECK(qa_sim_run_batch(NULL, 1, NULL, 0, sb) == QA_ERR_NULL);
}

/* a state beyond 1e6 stops the run after that controller period, flagged */
static void test_divergence(void)
{
    qa_sim_config c;
    qa_sim_summary s;
    base(&c);
    c.plant.dist[QA_CH_X].constant = QA_R(1e12);   /* ½ a Ts² = 1.25e7 m after one period */
    CHECK(qa_sim_run(&c, logbuf, ROWS, &s) == QA_OK);
    CHECK(s.diverged == 1 && s.steps == 1 && s.samples == 1);
    CHECK_NEAR(s.diverged_at_s, TS, 1e-15);
}

/* observer_init_from_state: 1 starts the position observers at x0 with ẑ3 = −g, 0 at zero;
 * the first logged row shows the estimate the first step used */
static void test_observer_init(void)
{
    qa_sim_config c;
    qa_sim_summary s;
    base(&c);
    c.x0[QA_S_X] = QA_R(0.25);
    c.x0[QA_S_VZ] = QA_R(0.5);
    CHECK(qa_sim_run(&c, logbuf, ROWS, &s) == QA_OK);
    CHECK(logbuf[QA_SIG_X_HAT * ROWS] == QA_R(0.25) && logbuf[QA_SIG_Z_HAT * ROWS] == QA_R(1.0));
    CHECK(logbuf[QA_SIG_VZ_HAT * ROWS] == QA_R(0.5) && logbuf[QA_SIG_XI_Z_HAT * ROWS] == -QA_G);
    c.observer_init_from_state = 0;
    CHECK(qa_sim_run(&c, logbuf, ROWS, &s) == QA_OK);
    CHECK(logbuf[QA_SIG_X_HAT * ROWS] == 0 && logbuf[QA_SIG_Z_HAT * ROWS] == 0 && logbuf[QA_SIG_XI_Z_HAT * ROWS] == 0);
    /* the logged true disturbance includes −g, the reference columns are the reference */
    CHECK_NEAR(logbuf[QA_SIG_XI_Z * ROWS + 10], -9.81 - 0.0, 1e-14);
    CHECK(logbuf[QA_SIG_Z_REF * ROWS + 10] == QA_R(1.0));
    /* non-ADRC outer laws log no estimates (NaN) */
    base(&c);
    c.outer = QA_OUTER_PID;
    CHECK(qa_sim_run(&c, logbuf, ROWS, &s) == QA_OK);
    CHECK(logbuf[QA_SIG_XI_X_HAT * ROWS + 5] != logbuf[QA_SIG_XI_X_HAT * ROWS + 5]);
    CHECK(logbuf[QA_SIG_EPSI_HAT * ROWS + 5] == logbuf[QA_SIG_EPSI_HAT * ROWS + 5]);   /* attitude ADRC: logged */
    CHECK(qa_signal_name(QA_SIG_THRUST) != NULL && qa_signal_name(QA_SIG_COUNT) == NULL && qa_signal_name(-1) == NULL);
}

int main(void)
{
    test_check_codes();
    test_rows();
    test_hover();
    test_summary_recomputed();
    test_batch_equals_single();
    test_divergence();
    test_observer_init();
    TEST_MAIN_END();
}
