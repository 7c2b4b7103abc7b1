/* flight_sim: hover trim on the rigid body, the Betaflight-like loop holding an angle,
 * the thrust map identified from the plant, and the paper's flight (§8) through the whole
 * chain: no wind (error < 5 cm after take-off and after the circle-start transient), the
 * fan (x-disturbance estimate larger nearest the fan), 20 % mass error with 30 ms link
 * latency (stable, no thrust-saturation lock-up). Every number passed explicitly. */
#include <stdlib.h>
#include "quadadrc/flight_sim.h"
#include "qa_test.h"

#define DEG (3.14159265358979323846 / 180.0)
#define G 9.81

/* §8 timeline: rise 0–10 s 0.05 → 1 m, hover 10–20, circle 20–30 (r 0.5, ω 2π/10),
 * hover 30–40 at the centre, descent 40–50 s. */
static void paper_reference(qa_reference *r)
{
    qa_ref_segment zero = { 0 };
    int i;
    r->count = 5;
    for (i = 0; i < 5; i++) r->seg[i] = zero;
    r->seg[0].kind = QA_REF_POLY; r->seg[0].t_begin = 0; r->seg[0].duration = 10;
    r->seg[0].p0[2] = 0.05; r->seg[0].p1[2] = 1.0;
    r->seg[1].kind = QA_REF_HOLD; r->seg[1].t_begin = 10; r->seg[1].p0[2] = 1.0;
    r->seg[2].kind = QA_REF_CIRCLE; r->seg[2].t_begin = 20; r->seg[2].p0[2] = 1.0;
    r->seg[2].radius = 0.5; r->seg[2].omega = 2 * 3.14159265358979323846 / 10;
    r->seg[3].kind = QA_REF_HOLD; r->seg[3].t_begin = 30; r->seg[3].p0[2] = 1.0;
    r->seg[4].kind = QA_REF_POLY; r->seg[4].t_begin = 40; r->seg[4].duration = 10;
    r->seg[4].p0[2] = 1.0; r->seg[4].p1[2] = 0.05;
}

/* the paper's flight configuration, every experiment number explicit */
static void paper_config(qa_flight_config *c)
{
    qa_real lam[QA_GPIO_MAX_N] = { 0 };
    int i, j;
    CHECK(qa_flight_config_default(c) == QA_OK);
    c->body.mass_kg = 0.45;
    c->pos0_m[0] = 0; c->pos0_m[1] = 0; c->pos0_m[2] = 0.05;
    c->ground_enabled = 1; c->ground_z_m = 0.05;
    c->bf.loop_hz = 4000;
    c->outer_loop.period_s = 0.005;
    c->duration_s = 50;
    c->outer_loop.z.mass_kg = 0.45; c->outer_loop.z.k1z = 6; c->outer_loop.z.k0z = 9;
    for (i = 0; i < 2; i++) { c->outer_loop.xy.k1[i] = 3; c->outer_loop.xy.k0[i] = 2.25; }
    c->outer_loop.observer_method = QA_DISC_RK4;
    CHECK(qa_gpio_gains_hurwitz(1, 4.0, 35.0, 0.0, lam) == QA_OK);
    for (i = 0; i < 3; i++) {
        c->outer_loop.obs[i].r = 1;
        for (j = 0; j < QA_GPIO_MAX_N; j++) c->outer_loop.obs[i].lambda[j] = lam[j];
    }
    c->mocap.rate_hz = 200; c->mocap.latency_s = 0.005; c->mocap.pos_noise_m = 0.0005;
    c->mocap.ang_noise_rad = 0.0035; c->mocap.drop_prob = 0.01; c->mocap.seed = 11;
    c->link.latency_s = 0.012; c->link.jitter_s = 0.006; c->link.loss_prob = 0.015; c->link.seed = 12;
    c->outer_loop.k_psi = 1; c->outer_loop.yaw_rate_max = 1; c->outer_loop.g = QA_G;
    paper_reference(&c->reference);
}

static qa_real *col(qa_real *buf, int cap, int sig) { return buf + (long)sig * cap; }

/* RMS and max of the true position error over rows with t in [t0, t1) */
static void err_stats(qa_real *buf, int cap, int n, double t0, double t1, double *rms, double *mx)
{
    double s = 0; int m = 0, i;
    *mx = 0;
    for (i = 0; i < n; i++) {
        double t = col(buf, cap, QA_FS_T)[i], e2 = 0; int a;
        if (t < t0 || t >= t1) continue;
        for (a = 0; a < 3; a++) {
            double e = col(buf, cap, QA_FS_X + a)[i] - col(buf, cap, QA_FS_X_REF + a)[i];
            e2 += e * e;
        }
        s += e2; m++;
        if (sqrt(e2) > *mx) *mx = sqrt(e2);
    }
    *rms = m ? sqrt(s / m) : 0;
}

static double mean_over(qa_real *buf, int cap, int n, int sig, double t0, double t1)
{
    double s = 0; int m = 0, i;
    for (i = 0; i < n; i++) {
        double t = col(buf, cap, QA_FS_T)[i];
        if (t >= t0 && t < t1) { s += col(buf, cap, sig)[i]; m++; }
    }
    return m ? s / m : 0;
}

static void test_hover_trim(void)
{
    /* Given the default rigid body hovering, when the rotors hold hover trim for 1 s,
     * then the mean rotor thrust is m g within 1 % and the drone stays put. */
    qa_rigid_params p;
    qa_rigid_state s;
    qa_real cmd[4], omc[4], pos[3] = { 0, 0, 1 };
    double sum = 0;
    int i, k, n = 4000;
    CHECK(qa_rigid_params_default(&p) == QA_OK);
    CHECK(qa_rigid_state_hover(&p, &s, pos, 0) == QA_OK);
    for (i = 0; i < 4; i++) omc[i] = s.omega_rad_s[i];
    CHECK(qa_rigid_omega_to_cmd(&p, omc, cmd) == QA_OK);
    for (k = 0; k < n; k++) {
        double f = 0;
        for (i = 0; i < 4; i++) f += p.k_thrust * s.omega_rad_s[i] * s.omega_rad_s[i];
        sum += f;
        CHECK(qa_rigid_step(&p, &s, cmd, 0, 0.00025, QA_RIGID_RK4) == QA_OK);
    }
    printf("hover trim: mean thrust %.5f N, m g %.5f N, cmd %.4f, z drift %.2e m\n", sum / n,
           p.mass_kg * G, (double)cmd[0], (double)s.pos_m[2] - 1);
    CHECK(fabs(sum / n - p.mass_kg * G) < 0.01 * p.mass_kg * G);
    CHECK(fabs(s.pos_m[2] - 1) < 0.01);
}

static void test_thrust_map(void)
{
    /* Given the thrust map identified from the plant, when the Betaflight-like loop at
     * zero attitude demand sends throttle µs for F, then the rotors in steady state give F. */
    qa_flight_config c;
    qa_bf bf;
    qa_bf_output o;
    qa_bf_measurement m = { 0, 0, { 0, 0, 0 } };
    qa_rc_channels rc;
    qa_stick_setpoint sp;
    double F[3] = { 2.0, 4.4145, 10.0 };
    int k, i;
    CHECK(qa_flight_config_default(&c) == QA_OK);
    for (k = 0; k < 3; k++) {
        qa_real omc[4];
        double f = 0;
        sp.roll_rad = 0; sp.pitch_rad = 0; sp.yaw_rate_rad_s = 0; sp.thrust_n = F[k];
        qa_stick_map_to_rc(&c.bf.sticks, &sp, &rc);
        CHECK(qa_bf_init(&bf, &c.bf) == QA_OK);
        qa_bf_step(&bf, &rc, &m, &o);
        qa_rigid_cmd_to_omega(&c.body, o.motor, omc);
        for (i = 0; i < 4; i++) f += c.body.k_thrust * omc[i] * omc[i];
        printf("thrust map: F %.3f N -> throttle %.0f us -> rotors %.4f N\n", F[k], (double)rc.throttle_us, f);
        /* 1 µs of throttle is ~0.02 N near hover: the rounding bound */
        CHECK(fabs(f - F[k]) < 0.03);
    }
}

static void test_angle_hold(void)
{
    /* Given the Betaflight-like loop on the rigid body at hover thrust, when roll 10° and
     * pitch −8° are commanded, then after 2 s both are held within 1°. */
    qa_flight_config c;
    qa_rigid_state s;
    qa_bf bf;
    qa_bf_output o;
    qa_bf_measurement m;
    qa_rc_channels rc;
    qa_stick_setpoint sp;
    qa_real pos[3] = { 0, 0, 10 }, eta[3];
    double dt, worst_r = 0, worst_p = 0;
    int k, i;
    CHECK(qa_flight_config_default(&c) == QA_OK);
    CHECK(qa_rigid_state_hover(&c.body, &s, pos, 0) == QA_OK);
    CHECK(qa_bf_init(&bf, &c.bf) == QA_OK);
    dt = qa_bf_dt(&bf);
    sp.roll_rad = 10 * DEG; sp.pitch_rad = -8 * DEG; sp.yaw_rate_rad_s = 0;
    sp.thrust_n = c.body.mass_kg * G / (cos(10 * DEG) * cos(8 * DEG));
    qa_stick_map_to_rc(&c.bf.sticks, &sp, &rc);
    for (k = 0; k < 12000; k++) {
        qa_quat_to_eta(s.quat, eta);
        m.roll_rad = eta[2]; m.pitch_rad = eta[1];
        for (i = 0; i < 3; i++) m.gyro_rad_s[i] = s.rates_rad_s[i];
        qa_bf_step(&bf, &rc, &m, &o);
        CHECK(qa_rigid_step(&c.body, &s, o.motor, 0, dt, QA_RIGID_RK4) == QA_OK);
        if (k * dt >= 2.0) {
            double er = fabs(eta[2] - 10 * DEG), ep = fabs(eta[1] + 8 * DEG);
            if (er > worst_r) worst_r = er;
            if (ep > worst_p) worst_p = ep;
        }
    }
    printf("angle hold: worst |roll err| %.3f deg, |pitch err| %.3f deg over 2..3 s\n", worst_r / DEG, worst_p / DEG);
    CHECK(worst_r < 1 * DEG);
    CHECK(worst_p < 1 * DEG);
}

static int run(const qa_flight_config *c, qa_real **buf, int *cap, qa_flight_summary *s)
{
    int st;
    *cap = qa_flight_rows(c);
    *buf = (qa_real *)malloc(sizeof(qa_real) * (size_t)QA_FS_COUNT * (size_t)*cap);
    st = qa_flight_run(c, *buf, *cap, s);
    return st;
}

static void test_paper_flight_no_wind(void)
{
    /* Given the paper's flight without wind, then after take-off the error stays below
     * 5 cm, and after the circle-start transient too. */
    qa_flight_config c;
    qa_flight_summary s;
    qa_real *buf;
    double rms, mx, rms2, mx2, rms3, mx3, xiz;
    int cap;
    paper_config(&c);
    CHECK(run(&c, &buf, &cap, &s) == QA_OK);
    CHECK(!s.diverged);
    err_stats(buf, cap, s.samples, 2.0, 20.0, &rms, &mx);
    err_stats(buf, cap, s.samples, 20.0, 24.0, &rms2, &mx2);
    err_stats(buf, cap, s.samples, 24.0, 30.0, &rms3, &mx3);
    xiz = mean_over(buf, cap, s.samples, QA_FS_XI_Z_HAT, 12, 20);
    printf("paper flight, no wind: 2-20 s rms %.4f max %.4f m; circle start 20-24 s max %.4f m; "
           "24-30 s rms %.4f max %.4f m; whole run rms %.4f max %.4f at %.2f s; mean xi_z_hat %.3f; "
           "thrust sat %d ticks; frames %d dropped %d; packets %d lost %d\n",
           rms, mx, mx2, rms3, mx3, (double)s.position_error_rms_m, (double)s.max_position_error_m,
           (double)s.max_position_error_at_s, xiz, s.thrust_saturated_steps, s.mocap_captured,
           s.mocap_dropped, s.link_sent, s.link_lost);
    {
        double r1, m1; int w;
        printf("  circle error by second:");
        for (w = 20; w < 40; w++) { err_stats(buf, cap, s.samples, w, w + 1, &r1, &m1); printf(" %d:%.3f", w, m1); }
        printf("\n");
    }
    CHECK(mx < 0.05);
    CHECK(mx3 < 0.05);
    CHECK(fabs(xiz + G) < 0.5);
    {
        /* closed-loop hover trim: the rotors carry m g over a hover second (19-20 s) */
        double f = mean_over(buf, cap, s.samples, QA_FS_THRUST_TRUE, 19, 20);
        printf("closed-loop hover: mean rotor thrust 19-20 s %.4f N vs m g %.4f N\n", f, 0.45 * G);
        CHECK(fabs(f - 0.45 * G) < 0.01 * 0.45 * G);
    }
    free(buf);
}

static void test_paper_flight_fan(void)
{
    /* Given the fan at x = -3 m (§8 table), when the drone flies the circle, then the
     * x-disturbance estimate is larger (more negative: the wind pushes +x... the estimate
     * is the acceleration the wind adds, +x) nearest the fan (x* = -0.5 m, t = 25 s) than
     * farthest (x* = +0.5 m, t = 20 / 30 s), and the error stays bounded. */
    qa_flight_config c;
    qa_flight_summary s;
    qa_real *buf;
    double near_xi = 0, far_xi = 0, rms, mx, hover_xi;
    int cap, i, nn = 0, nf = 0;
    paper_config(&c);
    c.wind.fan_enabled = 1;
    CHECK(run(&c, &buf, &cap, &s) == QA_OK);
    CHECK(!s.diverged);
    for (i = 0; i < s.samples; i++) {
        double t = col(buf, cap, QA_FS_T)[i], xr = col(buf, cap, QA_FS_X_REF)[i];
        if (t < 22 || t >= 30) continue;
        if (xr < -0.45) { near_xi += col(buf, cap, QA_FS_XI_X_HAT)[i]; nn++; }
        if (xr > 0.45) { far_xi += col(buf, cap, QA_FS_XI_X_HAT)[i]; nf++; }
    }
    near_xi /= nn; far_xi /= nf;
    hover_xi = mean_over(buf, cap, s.samples, QA_FS_XI_X_HAT, 15, 20);
    err_stats(buf, cap, s.samples, 2.0, 20.0, &rms, &mx);
    printf("paper flight, fan: xi_x_hat hover at x=0 (15-20 s) %.4f, nearest the fan (x*<-0.45) %.4f, "
           "farthest (x*>0.45) %.4f m/s^2; wind at drone hover %.3f m/s; 2-20 s rms %.4f max %.4f; "
           "whole run rms %.4f max %.4f m\n", hover_xi, near_xi, far_xi,
           mean_over(buf, cap, s.samples, QA_FS_WIND_X, 15, 20), rms, mx,
           (double)s.position_error_rms_m, (double)s.max_position_error_m);
    CHECK(near_xi > far_xi + 0.02);
    CHECK(hover_xi > 0.02);
    CHECK(s.max_position_error_m < 0.7);
    free(buf);
}

static void test_mass_error_latency(void)
{
    /* Given a controller mass 20 % below the plant's and a 30 ms link latency, then the
     * flight stays stable: error bounded, thrust never saturated for long. */
    qa_flight_config c;
    qa_flight_summary s;
    qa_real *buf;
    double rms, mx;
    int cap, k;
    for (k = 0; k < 2; k++) {
        paper_config(&c);
        c.body.mass_kg = 0.45;
        c.outer_loop.z.mass_kg = k == 0 ? 0.36 : 0.54;  /* -20 % and +20 % */
        c.link.latency_s = 0.030;
        CHECK(run(&c, &buf, &cap, &s) == QA_OK);
        CHECK(!s.diverged);
        err_stats(buf, cap, s.samples, 2.0, 20.0, &rms, &mx);
        printf("mass error %+.0f %%, link 30 ms: 2-20 s rms %.4f max %.4f m; whole run rms %.4f max %.4f m "
               "at %.2f s; thrust sat %d ticks, longest %.3f s; mean xi_z_hat %.3f\n",
               (c.outer_loop.z.mass_kg / c.body.mass_kg - 1) * 100, rms, mx, (double)s.position_error_rms_m,
               (double)s.max_position_error_m, (double)s.max_position_error_at_s, s.thrust_saturated_steps,
               (double)s.longest_thrust_saturation_s, mean_over(buf, cap, s.samples, QA_FS_XI_Z_HAT, 12, 20));
        CHECK(mx < 0.10);
        CHECK(s.max_position_error_m < 0.7);
        CHECK(s.longest_thrust_saturation_s < 0.25);
        free(buf);
    }
}

/* A drone far from its reference is reported lost at once, and the run stops there. */
static void test_divergence_flag(void)
{
    qa_flight_config c;
    qa_flight_summary s;
    CHECK(qa_flight_config_default(&c) == QA_OK);
    c.duration_s = QA_R(2.0);
    c.reference.count = 1;
    c.reference.seg[0].kind = QA_REF_HOLD;
    c.reference.seg[0].p0[0] = QA_R(50.0);   /* 50 m away: beyond divergence_error_m = 20 */
    CHECK(qa_flight_run(&c, NULL, 0, &s) == QA_OK);
    CHECK(s.diverged == 1);
    CHECK_NEAR(s.diverged_at_s, 0.0, 1e-12);
    CHECK(s.steps == 0);
    c.divergence_error_m = QA_R(0.0);        /* off: the run goes on (and the drone flies off) */
    CHECK(qa_flight_run(&c, NULL, 0, &s) == QA_OK);
    CHECK(s.diverged == 0 && s.steps == 400);
    c.divergence_error_m = QA_R(-1.0);
    CHECK(qa_flight_check(&c) == QA_ERR_PARAM);
}

int main(void)
{
    test_hover_trim();
    test_thrust_map();
    test_angle_hold();
    test_paper_flight_no_wind();
    test_paper_flight_fan();
    test_mass_error_latency();
    test_divergence_flag();
    TEST_MAIN_END();
}
