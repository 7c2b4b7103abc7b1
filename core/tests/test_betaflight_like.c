/* betaflight_like: angle-mode loop on a test-local rigid-body rotational model, mixer sign
 * pattern, desaturation, low-throttle authority, yaw rate, init errors, non-finite inputs. */
#include "quadadrc/betaflight_like.h"
#include "qa_test.h"

#define DEG (3.14159265358979323846 / 180.0)

/* ---- test-local plant: I w' = tau - w x I w, motors f = kT w^2 with first-order lag ----
 * 3-inch class: 0.45 kg, arm 0.046 m (x and y), 4 x 6.2 N at 3600 rad/s, tau_m 15 ms,
 * yaw torque kQ/kT = 0.012 m. Motor i at (x_i, y_i): 0 RR (-a,-a), 1 FR (+a,-a),
 * 2 RL (-a,+a), 3 FL (+a,+a); spin 0 CW, 1 CCW, 2 CCW, 3 CW; a CW rotor's reaction
 * torque on the body is +z. */
typedef struct {
    double q[4];      /* w x y z, body FLU -> world */
    double w[3];      /* p q r */
    double om[4];     /* rotor speeds */
    double dist[3];   /* constant disturbance torque, N m */
} plant_t;

static const double P_I[3] = { 4.0e-4, 4.5e-4, 7.5e-4 };
static const double P_A = 0.046, P_OMAX = 3600.0, P_KT = 4.8e-7, P_KQ = 0.012 * 4.8e-7;
static const double P_TAUM = 0.015;
static const double P_X[4] = { -1, 1, -1, 1 }, P_Y[4] = { -1, -1, 1, 1 };
static const double P_S[4] = { 1, -1, -1, 1 }; /* +1: CW rotor, body torque +z */

static void plant_init(plant_t *s, double hover_cmd)
{
    int i;
    s->q[0] = 1; s->q[1] = s->q[2] = s->q[3] = 0;
    s->w[0] = s->w[1] = s->w[2] = 0;
    for (i = 0; i < 4; i++) s->om[i] = hover_cmd * P_OMAX;
    s->dist[0] = s->dist[1] = s->dist[2] = 0;
}

static void plant_step(plant_t *s, const qa_real cmd[4], double dt)
{
    double tau[3] = { 0, 0, 0 }, Iw[3], c[3], dq[4], n;
    int i;
    for (i = 0; i < 4; i++) {
        double target = P_OMAX * (double)cmd[i];
        double f;
        s->om[i] += (target - s->om[i]) * (1.0 - exp(-dt / P_TAUM));
        f = P_KT * s->om[i] * s->om[i];
        tau[0] += P_Y[i] * P_A * f;
        tau[1] += -P_X[i] * P_A * f;
        tau[2] += P_S[i] * P_KQ * s->om[i] * s->om[i];
    }
    for (i = 0; i < 3; i++) { tau[i] += s->dist[i]; Iw[i] = P_I[i] * s->w[i]; }
    c[0] = s->w[1] * Iw[2] - s->w[2] * Iw[1];
    c[1] = s->w[2] * Iw[0] - s->w[0] * Iw[2];
    c[2] = s->w[0] * Iw[1] - s->w[1] * Iw[0];
    for (i = 0; i < 3; i++) s->w[i] += dt * (tau[i] - c[i]) / P_I[i];
    /* q' = 1/2 q (x) (0, w) */
    dq[0] = 0.5 * (-s->q[1] * s->w[0] - s->q[2] * s->w[1] - s->q[3] * s->w[2]);
    dq[1] = 0.5 * (s->q[0] * s->w[0] + s->q[2] * s->w[2] - s->q[3] * s->w[1]);
    dq[2] = 0.5 * (s->q[0] * s->w[1] - s->q[1] * s->w[2] + s->q[3] * s->w[0]);
    dq[3] = 0.5 * (s->q[0] * s->w[2] + s->q[1] * s->w[1] - s->q[2] * s->w[0]);
    n = 0;
    for (i = 0; i < 4; i++) { s->q[i] += dt * dq[i]; n += s->q[i] * s->q[i]; }
    n = sqrt(n);
    for (i = 0; i < 4; i++) s->q[i] /= n;
}

static void plant_measure(const plant_t *s, qa_bf_measurement *m, double *yaw)
{
    qa_real q[4], r, p, y;
    int i;
    for (i = 0; i < 4; i++) q[i] = (qa_real)s->q[i];
    qa_bf_euler_from_quat(q, &r, &p, &y);
    m->roll_rad = r;
    m->pitch_rad = p;
    for (i = 0; i < 3; i++) m->gyro_rad_s[i] = (qa_real)s->w[i];
    if (yaw) *yaw = (double)y;
}

/* hover: 4 kT om^2 = m g -> om = 1512 rad/s -> motor 0.42; throttle us via the mixer map */
static double hover_us(const qa_bf_params *p)
{
    double om = sqrt(0.45 * 9.81 / (4.0 * P_KT));
    double cmd = om / P_OMAX;
    double thr = (cmd - (double)p->motor_idle) / ((double)p->motor_max - (double)p->motor_idle);
    return (double)p->sticks.min_check_us + thr * ((double)p->sticks.us_max -
                                                   (double)p->sticks.min_check_us);
}

typedef struct {
    double final_err[2];   /* max |angle - target| over t in [1.0, 1.5] s, deg */
    double settle[2];      /* last time outside a +-10 % (1 deg) band, s */
    double overshoot[2];   /* deg beyond the target */
    double yaw_rate_err;   /* max |r - r*| over [1.0, 1.5] s, rad/s */
    double yaw_total;      /* psi change over the run, rad */
    int motors_ok;         /* all motors in [idle, 1] and finite */
    double max_iterm;
} run_result;

static run_result run_step(const qa_bf_params *p, double roll_deg, double pitch_deg,
                           double yaw_rate, const double dist[3], double t_end)
{
    qa_bf bf;
    plant_t s;
    qa_rc_channels rc;
    qa_bf_measurement meas;
    qa_bf_output out;
    run_result res;
    double dt, t, tgt[2], yaw0 = 0, yaw = 0;
    int k, n, a, sub;
    double hover_cmd = sqrt(0.45 * 9.81 / (4.0 * P_KT)) / P_OMAX;
    CHECK(qa_bf_init(&bf, p) == QA_OK);
    plant_init(&s, hover_cmd);
    if (dist) for (a = 0; a < 3; a++) s.dist[a] = dist[a];
    rc.roll_us = qa_stick_angle_to_us(&p->sticks, 0, (qa_real)(roll_deg * DEG), 0);
    rc.pitch_us = qa_stick_angle_to_us(&p->sticks, 1, (qa_real)(pitch_deg * DEG), 0);
    rc.yaw_us = qa_stick_yaw_rate_to_us(&p->sticks, (qa_real)yaw_rate, 0);
    rc.throttle_us = (qa_real)hover_us(p);
    tgt[0] = (double)qa_stick_us_to_angle(&p->sticks, 0, rc.roll_us, 0) / DEG;
    tgt[1] = (double)qa_stick_us_to_angle(&p->sticks, 1, rc.pitch_us, 0) / DEG;
    dt = (double)qa_bf_dt(&bf);
    n = (int)(t_end / dt + 0.5);
    for (a = 0; a < 2; a++) { res.final_err[a] = 0; res.settle[a] = 0; res.overshoot[a] = 0; }
    res.yaw_rate_err = 0;
    res.motors_ok = 1;
    res.max_iterm = 0;
    plant_measure(&s, &meas, &yaw0);
    for (k = 0; k < n; k++) {
        double ang[2];
        t = k * dt;
        plant_measure(&s, &meas, &yaw);
        qa_bf_step(&bf, &rc, &meas, &out);
        for (a = 0; a < 4; a++)
            if (!qa_isfinite(out.motor[a]) || out.motor[a] < p->motor_idle ||
                out.motor[a] > p->motor_max)
                res.motors_ok = 0;
        for (a = 0; a < 3; a++)
            if (fabs((double)out.iterm[a]) > res.max_iterm) res.max_iterm = fabs((double)out.iterm[a]);
        for (sub = 0; sub < 4; sub++) plant_step(&s, out.motor, dt / 4.0);
        ang[0] = (double)meas.roll_rad / DEG;
        ang[1] = (double)meas.pitch_rad / DEG;
        for (a = 0; a < 2; a++) {
            double e = ang[a] - tgt[a];
            double band = 0.1 * fabs(tgt[a]) > 0.2 ? 0.1 * fabs(tgt[a]) : 0.2;
            if (fabs(e) > band) res.settle[a] = t;
            if (t >= 1.0 && t <= 1.5 && fabs(e) > res.final_err[a]) res.final_err[a] = fabs(e);
            if (tgt[a] != 0 && e * (tgt[a] > 0 ? 1 : -1) > res.overshoot[a])
                res.overshoot[a] = e * (tgt[a] > 0 ? 1 : -1);
        }
        if (t >= 1.0 && t <= 1.5) {
            double re = fabs((double)meas.gyro_rad_s[2] -
                             (double)qa_stick_us_to_yaw_rate(&p->sticks, rc.yaw_us, 0));
            if (re > res.yaw_rate_err) res.yaw_rate_err = re;
        }
    }
    res.yaw_total = yaw - yaw0;
    return res;
}

static void test_init_errors(void)
{
    qa_bf bf;
    qa_bf_params p;
    qa_bf_params_default(&p);
    CHECK(qa_bf_init(&bf, &p) == QA_OK);
    CHECK_NEAR(qa_bf_dt(&bf), 1.0 / 4000.0, 1e-9);
    CHECK(qa_bf_init(0, &p) == QA_ERR_NULL);
    CHECK(qa_bf_init(&bf, 0) == QA_ERR_NULL);
    p.loop_hz = QA_R(50.0);
    CHECK(qa_bf_init(&bf, &p) == QA_ERR_DT);
    p.loop_hz = QA_R(-4000.0);
    CHECK(qa_bf_init(&bf, &p) == QA_ERR_DT);
    p.loop_hz = (qa_real)NAN;
    CHECK(qa_bf_init(&bf, &p) == QA_ERR_NONFINITE);
    qa_bf_params_default(&p); p.pid_p[1] = (qa_real)INFINITY;
    CHECK(qa_bf_init(&bf, &p) == QA_ERR_NONFINITE);
    qa_bf_params_default(&p); p.pid_d[0] = QA_R(-1.0);
    CHECK(qa_bf_init(&bf, &p) == QA_ERR_PARAM);
    qa_bf_params_default(&p); p.dterm_lpf1_hz = QA_R(2500.0); /* above Nyquist at 4 kHz */
    CHECK(qa_bf_init(&bf, &p) == QA_ERR_PARAM);
    qa_bf_params_default(&p); p.motor_idle = QA_R(0.6);
    CHECK(qa_bf_init(&bf, &p) == QA_ERR_PARAM);
    qa_bf_params_default(&p); p.pidsum_limit = QA_R(50.0);
    CHECK(qa_bf_init(&bf, &p) == QA_ERR_PARAM);
    qa_bf_params_default(&p); p.sticks.sign[0] = 2;
    CHECK(qa_bf_init(&bf, &p) == QA_ERR_PARAM);
    qa_bf_params_default(&p); p.loop_hz = QA_R(8000.0);
    CHECK(qa_bf_init(&bf, &p) == QA_OK);
    CHECK_NEAR(qa_bf_dt(&bf), 1.0 / 8000.0, 1e-9);
}

static void test_mixer_signs(void)
{
    qa_bf_params p;
    qa_real sum[3], m[4], thr;
    qa_bf_params_default(&p);
    /* positive roll sum (roll right, +p in FLU) raises the LEFT motors 2 RL, 3 FL */
    sum[0] = QA_R(100.0); sum[1] = QA_R(0.0); sum[2] = QA_R(0.0);
    qa_bf_mix(&p, sum, QA_R(0.5), m, &thr, 0);
    CHECK(m[2] > m[0] && m[2] > m[1] && m[3] > m[0] && m[3] > m[1]);
    CHECK_NEAR(m[2] - m[0], 2.0 * 0.1 * (1.0 - 0.055), 1e-6);
    /* positive pitch sum (nose down, +q) raises the REAR motors 0 RR, 2 RL */
    sum[0] = QA_R(0.0); sum[1] = QA_R(100.0);
    qa_bf_mix(&p, sum, QA_R(0.5), m, &thr, 0);
    CHECK(m[0] > m[1] && m[0] > m[3] && m[2] > m[1] && m[2] > m[3]);
    /* positive yaw sum (+r, counter-clockwise) raises the CW motors 0 RR, 3 FL, whose
     * reaction torque on the body is +z (Betaflight negates the yaw PID before its table) */
    sum[1] = QA_R(0.0); sum[2] = QA_R(100.0);
    qa_bf_mix(&p, sum, QA_R(0.5), m, &thr, 0);
    CHECK(m[0] > m[1] && m[0] > m[2] && m[3] > m[1] && m[3] > m[2]);
    /* the test plant agrees: these motor patterns give +tau_x, +tau_y, +tau_z */
    {
        plant_t s;
        qa_real cmd[4];
        int i;
        for (i = 0; i < 3; i++) {
            int j;
            sum[0] = sum[1] = sum[2] = QA_R(0.0);
            sum[i] = QA_R(100.0);
            qa_bf_mix(&p, sum, QA_R(0.5), cmd, &thr, 0);
            plant_init(&s, 0.0);
            for (j = 0; j < 4; j++) s.om[j] = P_OMAX * (double)cmd[j];
            for (j = 0; j < 40; j++) plant_step(&s, cmd, 0.0001);
            CHECK(s.w[i] > 0);
            CHECK(fabs(s.w[(i + 1) % 3]) < 1e-6 * fabs(s.w[i]) + 1e-12);
        }
    }
}

static void test_desaturation(void)
{
    qa_bf_params p;
    qa_real sum[3], m[4], thr, range;
    unsigned f;
    int i, j, k, ok = 1;
    double thrs[5] = { 0.0, 0.05, 0.3, 0.5, 0.95 };
    qa_bf_params_default(&p);
    /* large sums at every throttle keep every motor in [idle, 1] */
    for (i = 0; i < 5; i++)
        for (j = -1; j <= 1; j += 2)
            for (k = -1; k <= 1; k += 2) {
                int q;
                sum[0] = (qa_real)(j * 500); sum[1] = (qa_real)(k * 450);
                sum[2] = (qa_real)(j * k * 400);
                f = qa_bf_mix(&p, sum, (qa_real)thrs[i], m, &thr, &range);
                if (!(f & QA_BF_MIX_SATURATED)) ok = 0;
                for (q = 0; q < 4; q++)
                    if (m[q] < p.motor_idle || m[q] > p.motor_max) ok = 0;
            }
    CHECK(ok);
    /* near full throttle a roll demand lowers the throttle so the top motor sits at 1 */
    sum[0] = QA_R(300.0); sum[1] = sum[2] = QA_R(0.0);
    f = qa_bf_mix(&p, sum, QA_R(0.95), m, &thr, &range);
    CHECK(!(f & QA_BF_MIX_SATURATED));
    CHECK_NEAR(range, 0.6, 1e-6);
    CHECK_NEAR(m[2], 1.0, 1e-6);
    CHECK_NEAR(thr, 0.7, 1e-6);
    CHECK_NEAR(m[2] - m[0], 0.6 * (1.0 - 0.055), 1e-6); /* full differential kept */
    /* airmode off at zero throttle: half the authority (0.5 + throttle), throttle raised
     * so the low side sits at idle */
    sum[0] = QA_R(200.0);
    qa_bf_mix(&p, sum, QA_R(0.0), m, &thr, 0);
    CHECK_NEAR(m[0], 0.055, 1e-6);
    CHECK_NEAR(m[2] - m[0], 0.2 * (1.0 - 0.055), 1e-6);
    p.airmode = 1;
    qa_bf_mix(&p, sum, QA_R(0.0), m, &thr, 0);
    CHECK_NEAR(m[2] - m[0], 0.4 * (1.0 - 0.055), 1e-6);
    /* PID sums beyond pidsum_limit are clipped and flagged */
    p.airmode = 0;
    sum[0] = QA_R(900.0);
    f = qa_bf_mix(&p, sum, QA_R(0.5), m, &thr, &range);
    CHECK(f & QA_BF_PIDSUM_LIMITED);
    CHECK_NEAR(range, 1.0, 1e-6);
}

static void test_angle_hold(void)
{
    qa_bf_params p;
    run_result r;
    qa_bf_params_default(&p);
    /* 10 deg roll step with Betaflight 4.4 default gains, angle strength 50 */
    r = run_step(&p, 10.0, 0.0, 0.0, 0, 1.5);
    printf("roll 10 deg: settle(10%%) %.3f s, overshoot %.3f deg, err[1,1.5 s] %.4f deg\n",
           r.settle[0], r.overshoot[0], r.final_err[0]);
    CHECK(r.final_err[0] < 1.0);
    CHECK(r.final_err[1] < 0.2);        /* pitch undisturbed */
    CHECK(r.settle[0] < 0.5);
    CHECK(r.overshoot[0] < 1.0);
    CHECK(r.motors_ok);
    /* pitch */
    r = run_step(&p, 0.0, 10.0, 0.0, 0, 1.5);
    printf("pitch 10 deg: settle(10%%) %.3f s, overshoot %.3f deg, err[1,1.5 s] %.4f deg\n",
           r.settle[1], r.overshoot[1], r.final_err[1]);
    CHECK(r.final_err[1] < 1.0);
    CHECK(r.settle[1] < 0.5);
    CHECK(r.motors_ok);
    /* both at once, negative roll, and a constant disturbance torque (CG offset) that the
     * I term must absorb within its limit */
    {
        double dist[3] = { 0.008, -0.008, 0.0 };
        r = run_step(&p, -10.0, 10.0, 0.0, dist, 1.5);
        printf("roll -10 / pitch 10 with disturbance: settle %.3f / %.3f s, err %.4f / %.4f "
               "deg, max |I| %.1f\n", r.settle[0], r.settle[1], r.final_err[0],
               r.final_err[1], r.max_iterm);
        CHECK(r.final_err[0] < 1.0 && r.final_err[1] < 1.0);
        CHECK(r.settle[0] < 0.5 && r.settle[1] < 0.5);
        CHECK(r.max_iterm <= 400.0);
        CHECK(r.max_iterm > 10.0); /* the I term really carried the disturbance */
        CHECK(r.motors_ok);
    }
    /* the loop rate is a parameter: 2 kHz and 8 kHz behave alike */
    p.loop_hz = QA_R(2000.0);
    r = run_step(&p, 10.0, 0.0, 0.0, 0, 1.5);
    printf("roll 10 deg at 2 kHz: settle %.3f s, err %.4f deg\n", r.settle[0], r.final_err[0]);
    CHECK(r.final_err[0] < 1.0 && r.settle[0] < 0.5);
    p.loop_hz = QA_R(8000.0);
    r = run_step(&p, 10.0, 0.0, 0.0, 0, 1.5);
    printf("roll 10 deg at 8 kHz: settle %.3f s, err %.4f deg\n", r.settle[0], r.final_err[0]);
    CHECK(r.final_err[0] < 1.0 && r.settle[0] < 0.5);
    /* at 1 kHz the 500 Hz gyro filter sits on the Nyquist frequency: refused */
    p.loop_hz = QA_R(1000.0);
    {
        qa_bf bf;
        CHECK(qa_bf_init(&bf, &p) == QA_ERR_PARAM);
    }
}

static void test_yaw_rate(void)
{
    qa_bf_params p;
    run_result r;
    double cmd;
    qa_bf_params_default(&p);
    /* yaw stick right 67 us -> r* = -90 deg/s (nose right, clockwise from above) */
    cmd = -90.0 * DEG;
    r = run_step(&p, 0.0, 0.0, cmd, 0, 1.5);
    printf("yaw rate -90 deg/s: max |r - r*| over [1, 1.5] s = %.4f rad/s, psi change %.3f rad\n",
           r.yaw_rate_err, r.yaw_total);
    CHECK(r.yaw_rate_err < 0.05 * 90.0 * DEG);
    CHECK(r.yaw_total < -1.0);      /* heading decreased: turned right */
    CHECK(r.final_err[0] < 0.5 && r.final_err[1] < 0.5);
    CHECK(r.motors_ok);
}

static void test_stick_signs_closed_loop(void)
{
    /* a positive roll stick rolls right (phi > 0: y'' = -(F/m) sin(phi) < 0, toward -y);
     * a forward pitch stick pitches nose down (theta > 0: x'' = (F/m) sin(theta) > 0) */
    qa_bf_params p;
    qa_bf bf;
    plant_t s;
    qa_rc_channels rc;
    qa_bf_measurement meas;
    qa_bf_output out;
    int k;
    double R13, R23;
    qa_bf_params_default(&p);
    CHECK(qa_bf_init(&bf, &p) == QA_OK);
    plant_init(&s, 0.42);
    rc.roll_us = QA_R(1600.0); rc.pitch_us = QA_R(1600.0); rc.yaw_us = QA_R(1500.0);
    rc.throttle_us = (qa_real)hover_us(&p);
    for (k = 0; k < 2000; k++) {
        plant_measure(&s, &meas, 0);
        qa_bf_step(&bf, &rc, &meas, &out);
        plant_step(&s, out.motor, qa_bf_dt(&bf));
    }
    CHECK(meas.roll_rad > QA_R(0.15) && meas.pitch_rad > QA_R(0.15));
    /* thrust direction R e3 in the world: x-component > 0 (forward), y-component < 0 (right) */
    R13 = 2.0 * (s.q[1] * s.q[3] + s.q[0] * s.q[2]);
    R23 = 2.0 * (s.q[2] * s.q[3] - s.q[0] * s.q[1]);
    CHECK(R13 > 0.1);
    CHECK(R23 < -0.1);
}

static void test_low_throttle_iterm(void)
{
    qa_bf_params p;
    qa_bf bf;
    qa_rc_channels rc;
    qa_bf_measurement meas;
    qa_bf_output out;
    int k;
    unsigned f = 0;
    qa_bf_params_default(&p);
    CHECK(qa_bf_init(&bf, &p) == QA_OK);
    rc.roll_us = QA_R(1700.0); rc.pitch_us = QA_R(1500.0); rc.yaw_us = QA_R(1500.0);
    rc.throttle_us = QA_R(1000.0);
    meas.roll_rad = meas.pitch_rad = QA_R(0.0);
    meas.gyro_rad_s[0] = meas.gyro_rad_s[1] = meas.gyro_rad_s[2] = QA_R(0.0);
    for (k = 0; k < 400; k++) f |= qa_bf_step(&bf, &rc, &meas, &out);
    CHECK(f & QA_BF_ITERM_RESET);
    CHECK(out.iterm[0] == 0);
    /* motors still at or above idle and the roll authority is there (halved) */
    CHECK(out.motor[2] > out.motor[0]);
    CHECK(out.motor[0] >= p.motor_idle);
    /* with airmode the I term is allowed to build */
    p.airmode = 1;
    CHECK(qa_bf_init(&bf, &p) == QA_OK);
    for (k = 0; k < 400; k++) qa_bf_step(&bf, &rc, &meas, &out);
    CHECK(out.iterm[0] > 0);
}

static void test_nonfinite(void)
{
    qa_bf_params p;
    qa_bf bf;
    qa_rc_channels rc;
    qa_bf_measurement meas;
    qa_bf_output out;
    int k, i, ok = 1;
    unsigned f;
    qa_real bad[3];
    bad[0] = (qa_real)NAN; bad[1] = (qa_real)INFINITY; bad[2] = -(qa_real)INFINITY;
    qa_bf_params_default(&p);
    CHECK(qa_bf_init(&bf, &p) == QA_OK);
    for (k = 0; k < 300; k++) {
        qa_real b = bad[k % 3];
        rc.roll_us = (k & 1) ? b : QA_R(1600.0);
        rc.pitch_us = (k & 2) ? b : QA_R(1400.0);
        rc.yaw_us = (k & 4) ? b : QA_R(1500.0);
        rc.throttle_us = (k & 8) ? b : QA_R(1400.0);
        meas.roll_rad = (k & 16) ? b : QA_R(0.01);
        meas.pitch_rad = (k & 32) ? b : QA_R(-0.01);
        meas.gyro_rad_s[0] = (k & 64) ? b : QA_R(0.1);
        meas.gyro_rad_s[1] = (k & 128) ? b : QA_R(-0.1);
        meas.gyro_rad_s[2] = (k % 5 == 0) ? b : QA_R(0.0);
        f = qa_bf_step(&bf, &rc, &meas, &out);
        if ((k & 15) && !(f & QA_BF_NONFINITE_RC)) ok = 0;
        for (i = 0; i < 4; i++)
            if (!qa_isfinite(out.motor[i]) || out.motor[i] < p.motor_idle ||
                out.motor[i] > p.motor_max)
                ok = 0;
        for (i = 0; i < 3; i++)
            if (!qa_isfinite(out.pid_sum[i]) || !qa_isfinite(out.iterm[i])) ok = 0;
    }
    CHECK(ok);
    /* NULL rc / measurement pointers: safe values, flags, finite motors */
    f = qa_bf_step(&bf, 0, 0, &out);
    CHECK(f & QA_BF_NONFINITE_RC);
    CHECK(f & QA_BF_NONFINITE_MEAS);
    for (i = 0; i < 4; i++) CHECK(qa_isfinite(out.motor[i]));
    /* a non-finite measurement holds the last good value: a single NaN gyro sample in
     * hover changes nothing */
    {
        qa_bf a, b;
        qa_bf_output oa, ob;
        CHECK(qa_bf_init(&a, &p) == QA_OK);
        rc.roll_us = rc.pitch_us = rc.yaw_us = QA_R(1500.0);
        rc.throttle_us = QA_R(1400.0);
        meas.roll_rad = meas.pitch_rad = QA_R(0.0);
        meas.gyro_rad_s[0] = meas.gyro_rad_s[1] = meas.gyro_rad_s[2] = QA_R(0.0);
        for (k = 0; k < 10; k++) qa_bf_step(&a, &rc, &meas, &oa);
        b = a;
        meas.gyro_rad_s[0] = (qa_real)NAN;
        f = qa_bf_step(&a, &rc, &meas, &oa);
        meas.gyro_rad_s[0] = QA_R(0.0);
        qa_bf_step(&b, &rc, &meas, &ob);
        CHECK(f & QA_BF_NONFINITE_MEAS);
        for (i = 0; i < 4; i++) CHECK(oa.motor[i] == ob.motor[i]);
    }
    /* quaternion helper */
    {
        qa_real q[4], r, pt, y;
        q[0] = (qa_real)NAN; q[1] = q[2] = q[3] = QA_R(0.0);
        CHECK(qa_bf_euler_from_quat(q, &r, &pt, &y) == QA_ERR_NONFINITE);
        CHECK(r == 0 && pt == 0 && y == 0);
        /* rotation about +y by 0.3 rad: theta = 0.3 (nose down in FLU) */
        q[0] = QA_COS(QA_R(0.15)); q[1] = QA_R(0.0); q[2] = QA_SIN(QA_R(0.15)); q[3] = QA_R(0.0);
        CHECK(qa_bf_euler_from_quat(q, &r, &pt, &y) == QA_OK);
        CHECK_NEAR(pt, 0.3, 1e-6);
        CHECK_NEAR(r, 0.0, 1e-6);
    }
}

int main(void)
{
    test_init_errors();
    test_mixer_signs();
    test_desaturation();
    test_angle_hold();
    test_yaw_rate();
    test_stick_signs_closed_loop();
    test_low_throttle_iterm();
    test_nonfinite();
    TEST_MAIN_END();
}
