/* Outer-loop setpoints <-> RC microseconds through Betaflight's stick processing.
 *
 * Betaflight facts used (read in Betaflight's source, no code copied):
 * - fc/rc.c updateRcCommands: rcCommand = |rcData - mid_rc| limited to 500, minus the
 *   deadband, signed by the side of mid_rc; rcDeflection = rcCommand / (500 - deadband).
 *   The yaw rcCommand is negated (times -GET_DIRECTION(yaw_control_reversed)), so a
 *   yaw stick above mid gives a negative yaw setpoint.
 * - fc/rc.c throttle: clamp(rcData, min_check, 2000), rescaled so min_check..2000 maps
 *   to 1000..2000 (then the throttle curve, linear with thr_mid 50 / thr_expo 0), and
 *   mixer.c: throttle = (rcCommand[THROTTLE] - 1000) / 1000 in [0, 1].
 * - fc/rc.c applyBetaflightRates: expo x*|x|^3*e + x*(1-e); rcRate = rc_rate/100, above
 *   2.0 increased by 14.54*(rcRate-2); rate = 200*rcRate*x; super rate factor
 *   1/clamp(1 - |x|*srate/100, 0.01, 1). applyActualRates: centre = rc_rate*10,
 *   rate = x*centre + max(0, srate*10 - centre)*|x|*(x^5*e + x*(1-e)).
 *   calculateSetpointRate constrains to rate_limit (default 1998 deg/s).
 * - flight/pid.c pidLevel (4.5+): angleTarget = angle_limit * setpointRate / maxRate,
 *   i.e. the rate curve normalised to full stick, clamped to +-angle_limit. In 4.3/4.4
 *   the target is level_angle_limit * rcDeflection. With linear rates (ACTUAL, 67/67,
 *   expo 0) both give angle_limit * (us - 1500) / 500.
 *
 * Sign conclusion (QUADX mixer table in flight/mixer_init.c, throttle/roll/pitch/yaw:
 * REAR_R {1,-1,1,-1}, FRONT_R {1,-1,-1,1}, REAR_L {1,1,1,1}, FRONT_L {1,1,-1,-1}, and
 * mixer.c negates the yaw PID sum unless yaw_motors_reversed):
 *   positive roll PID raises the left motors: roll right;
 *   positive pitch PID raises the rear motors: nose down;
 *   positive yaw PID (after the negation) raises the CW motors REAR_R, FRONT_L, whose
 *   reaction torque turns the body counter-clockwise seen from above.
 * For negative feedback Betaflight's gyro/attitude must then read roll right, nose down
 * and counter-clockwise as positive: exactly p, q, r and phi, theta of the FLU body
 * (rotation about +x lowers the right side, about +y (left) lowers the nose). Hence a
 * roll/pitch stick above mid means phi*, theta* > 0 (theta > 0 accelerates +x, as in the
 * paper's eq. (1)), and a yaw stick above mid means r* < 0 (nose right). */
#include "quadadrc/stick_map.h"

#define SM_DEG2RAD (QA_PI / QA_R(180.0))
#define SM_RAD2DEG (QA_R(180.0) / QA_PI)

static qa_real sm_round_us(qa_real x)
{
    /* floor(x + 0.5) for the positive microsecond range (no floor() in the QA_ set) */
    long i = (long)(x + QA_R(0.5));
    if ((qa_real)i > x + QA_R(0.5)) i -= 1;
    return (qa_real)i;
}

void qa_stick_map_default(qa_stick_map *m)
{
    int a;
    if (!m) return;
    m->us_min = QA_R(1000.0);
    m->us_mid = QA_R(1500.0);
    m->us_max = QA_R(2000.0);
    m->deadband_us = QA_R(0.0);
    m->yaw_deadband_us = QA_R(0.0);
    m->min_check_us = QA_R(1050.0);          /* Betaflight rx `min_check` default */
    m->rates_type = QA_RATES_ACTUAL;         /* Betaflight default rates_type since 4.3 */
    for (a = 0; a < 3; a++) {
        /* linear: centre sensitivity = max rate = 670 deg/s (DESIGN.md) */
        m->rates[a].rc_rate = QA_R(67.0);
        m->rates[a].super_rate = QA_R(67.0);
        m->rates[a].expo = QA_R(0.0);
        m->rate_limit_dps[a] = QA_R(1998.0); /* Betaflight `rate_limit` default */
    }
    m->angle_limit_deg = QA_R(60.0);         /* Betaflight 4.5+ `angle_limit` default */
    m->angle_from_rates = 1;
    m->sign[QA_AXIS_ROLL] = 1;
    m->sign[QA_AXIS_PITCH] = 1;
    m->sign[QA_AXIS_YAW] = -1;
    m->thrust_table_len = 0;
    for (a = 0; a < QA_STICK_TABLE_MAX; a++) {
        m->thrust_table_us[a] = QA_R(0.0);
        m->thrust_table_n[a] = QA_R(0.0);
    }
    m->thrust_max_n = QA_R(25.0);
    m->thrust_gamma = QA_R(2.0);
    m->thrust_offset = QA_R(0.0);
}

/* raw curve, no rate limit; x in [-1, 1] */
static qa_real sm_rate_raw(const qa_stick_map *m, int axis, qa_real x)
{
    const qa_rate_curve *c = &m->rates[axis];
    qa_real ax = QA_FABS(x);
    qa_real e = c->expo / QA_R(100.0);
    if (m->rates_type == QA_RATES_BETAFLIGHT) {
        qa_real xs = x * ax * ax * ax * e + x * (QA_R(1.0) - e);
        qa_real rc = c->rc_rate / QA_R(100.0);
        qa_real rate;
        if (rc > QA_R(2.0)) rc += QA_R(14.54) * (rc - QA_R(2.0));
        rate = QA_R(200.0) * rc * xs;
        if (c->super_rate > 0) {
            qa_real den = qa_clamp(QA_R(1.0) - ax * c->super_rate / QA_R(100.0),
                                   QA_R(0.01), QA_R(1.0));
            rate /= den;
        }
        return rate;
    } else {
        qa_real x5 = x * x * x * x * x;
        qa_real shaped = ax * (x5 * e + x * (QA_R(1.0) - e));
        qa_real centre = c->rc_rate * QA_R(10.0);
        qa_real move = c->super_rate * QA_R(10.0) - centre;
        if (move < 0) move = QA_R(0.0);
        return x * centre + move * shaped;
    }
}

qa_real qa_stick_rate_dps(const qa_stick_map *m, int axis, qa_real deflection)
{
    qa_real lim;
    if (!m || axis < 0 || axis > 2 || !qa_isfinite(deflection)) return QA_R(0.0);
    deflection = qa_clamp(deflection, QA_R(-1.0), QA_R(1.0));
    lim = m->rate_limit_dps[axis];
    return qa_clamp(sm_rate_raw(m, axis, deflection), -lim, lim);
}

qa_status qa_stick_map_validate(const qa_stick_map *m)
{
    int a, i;
    if (!m) return QA_ERR_NULL;
    if (!qa_isfinite(m->us_min) || !qa_isfinite(m->us_mid) || !qa_isfinite(m->us_max) ||
        !qa_isfinite(m->deadband_us) || !qa_isfinite(m->yaw_deadband_us) ||
        !qa_isfinite(m->min_check_us) || !qa_isfinite(m->angle_limit_deg) ||
        !qa_isfinite(m->thrust_max_n) || !qa_isfinite(m->thrust_gamma) ||
        !qa_isfinite(m->thrust_offset))
        return QA_ERR_NONFINITE;
    if (!(m->us_min < m->us_mid && m->us_mid < m->us_max)) return QA_ERR_PARAM;
    if (m->deadband_us < 0 || m->yaw_deadband_us < 0 ||
        m->deadband_us >= m->us_max - m->us_mid || m->deadband_us >= m->us_mid - m->us_min ||
        m->yaw_deadband_us >= m->us_max - m->us_mid ||
        m->yaw_deadband_us >= m->us_mid - m->us_min)
        return QA_ERR_PARAM;
    if (m->min_check_us < m->us_min || m->min_check_us >= m->us_max) return QA_ERR_PARAM;
    if (m->rates_type != QA_RATES_BETAFLIGHT && m->rates_type != QA_RATES_ACTUAL)
        return QA_ERR_METHOD;
    for (a = 0; a < 3; a++) {
        const qa_rate_curve *c = &m->rates[a];
        if (!qa_isfinite(c->rc_rate) || !qa_isfinite(c->super_rate) ||
            !qa_isfinite(c->expo) || !qa_isfinite(m->rate_limit_dps[a]))
            return QA_ERR_NONFINITE;
        if (c->rc_rate < 0 || c->rc_rate > QA_R(255.0) || c->super_rate < 0 ||
            c->super_rate > QA_R(255.0) || c->expo < 0 || c->expo > QA_R(100.0))
            return QA_ERR_PARAM;
        if (m->rates_type == QA_RATES_BETAFLIGHT && c->super_rate > QA_R(100.0))
            return QA_ERR_PARAM;
        if (!(m->rate_limit_dps[a] > 0)) return QA_ERR_PARAM;
        if (!(qa_stick_rate_dps(m, a, QA_R(1.0)) > 0)) return QA_ERR_PARAM; /* no max rate */
        if (m->sign[a] != 1 && m->sign[a] != -1) return QA_ERR_PARAM;
    }
    if (!(m->angle_limit_deg > 0) || m->angle_limit_deg > QA_R(90.0)) return QA_ERR_PARAM;
    if (m->angle_from_rates != 0 && m->angle_from_rates != 1) return QA_ERR_PARAM;
    if (m->thrust_table_len == 0) {
        if (!(m->thrust_max_n > 0) || !(m->thrust_gamma > 0) || m->thrust_offset < 0 ||
            !(m->thrust_offset < QA_R(1.0)))
            return QA_ERR_PARAM;
    } else {
        if (m->thrust_table_len < 2 || m->thrust_table_len > QA_STICK_TABLE_MAX)
            return QA_ERR_CAPACITY;
        for (i = 0; i < m->thrust_table_len; i++) {
            if (!qa_isfinite(m->thrust_table_us[i]) || !qa_isfinite(m->thrust_table_n[i]))
                return QA_ERR_NONFINITE;
            if (m->thrust_table_n[i] < 0) return QA_ERR_PARAM;
            if (i > 0 && !(m->thrust_table_us[i] > m->thrust_table_us[i - 1] &&
                           m->thrust_table_n[i] > m->thrust_table_n[i - 1]))
                return QA_ERR_PARAM; /* must be strictly increasing: invertible */
        }
    }
    return QA_OK;
}

qa_status qa_stick_map_set_thrust_table(qa_stick_map *m, const qa_real *us,
                                        const qa_real *thrust_n, int n)
{
    qa_stick_map t;
    int i;
    if (!m || !us || !thrust_n) return QA_ERR_NULL;
    if (n < 2 || n > QA_STICK_TABLE_MAX) return QA_ERR_CAPACITY;
    t = *m;
    t.thrust_table_len = n;
    for (i = 0; i < n; i++) {
        t.thrust_table_us[i] = us[i];
        t.thrust_table_n[i] = thrust_n[i];
    }
    {
        qa_status s = qa_stick_map_validate(&t);
        if (s != QA_OK) return s;
    }
    *m = t;
    return QA_OK;
}

static qa_real sm_throttle_fraction(const qa_stick_map *m, qa_real us)
{
    return qa_clamp((us - m->min_check_us) / (m->us_max - m->min_check_us),
                    QA_R(0.0), QA_R(1.0));
}

static qa_real sm_param_thrust(const qa_stick_map *m, qa_real t)
{
    qa_real base = m->thrust_offset + (QA_R(1.0) - m->thrust_offset) * t;
    if (base <= 0) return QA_R(0.0);
    return m->thrust_max_n * QA_POW(base, m->thrust_gamma);
}

qa_status qa_stick_map_set_thrust_hover(qa_stick_map *m, qa_real hover_us,
                                        qa_real hover_thrust_n, qa_real gamma,
                                        qa_real offset)
{
    qa_stick_map t;
    qa_real base;
    qa_status s;
    if (!m) return QA_ERR_NULL;
    if (!qa_isfinite(hover_us) || !qa_isfinite(hover_thrust_n) || !qa_isfinite(gamma) ||
        !qa_isfinite(offset))
        return QA_ERR_NONFINITE;
    if (!(hover_thrust_n > 0) || !(gamma > 0) || offset < 0 || !(offset < QA_R(1.0)))
        return QA_ERR_PARAM;
    if (!(hover_us > m->min_check_us) || !(hover_us < m->us_max)) return QA_ERR_PARAM;
    t = *m;
    t.thrust_table_len = 0;
    t.thrust_gamma = gamma;
    t.thrust_offset = offset;
    base = offset + (QA_R(1.0) - offset) * sm_throttle_fraction(&t, hover_us);
    t.thrust_max_n = hover_thrust_n / QA_POW(base, gamma);
    s = qa_stick_map_validate(&t);
    if (s != QA_OK) return s;
    *m = t;
    return QA_OK;
}

static qa_real sm_deadband(const qa_stick_map *m, int axis)
{
    return axis == QA_AXIS_YAW ? m->yaw_deadband_us : m->deadband_us;
}

qa_real qa_stick_deflection(const qa_stick_map *m, int axis, qa_real us, unsigned *flags)
{
    qa_real d, h, db, ad;
    unsigned f = 0;
    if (!m || axis < 0 || axis > 2) return QA_R(0.0);
    if (!qa_isfinite(us)) {
        f |= (QA_STICK_NAN_ROLL << axis);
        if (flags) *flags |= f;
        return QA_R(0.0);
    }
    d = us - m->us_mid;
    h = (d >= 0) ? (m->us_max - m->us_mid) : (m->us_mid - m->us_min);
    db = sm_deadband(m, axis);
    ad = QA_FABS(d);
    if (ad > h) { ad = h; f |= (QA_STICK_SAT_ROLL << axis); }
    ad = (ad > db) ? (ad - db) / (h - db) : QA_R(0.0);
    if (flags) *flags |= f;
    return (d >= 0) ? ad : -ad;
}

qa_real qa_stick_deflection_to_us(const qa_stick_map *m, int axis, qa_real deflection)
{
    qa_real h, db, ax;
    if (!m || axis < 0 || axis > 2) return QA_R(1500.0);
    if (!qa_isfinite(deflection)) return m->us_mid;
    deflection = qa_clamp(deflection, QA_R(-1.0), QA_R(1.0));
    if (deflection == 0) return m->us_mid;
    h = (deflection > 0) ? (m->us_max - m->us_mid) : (m->us_mid - m->us_min);
    db = sm_deadband(m, axis);
    ax = QA_FABS(deflection) * (h - db) + db;
    return (deflection > 0) ? m->us_mid + ax : m->us_mid - ax;
}

qa_real qa_stick_angle_target_deg(const qa_stick_map *m, int axis, qa_real deflection)
{
    qa_real lim, a;
    if (!m || axis < 0 || axis > 1 || !qa_isfinite(deflection)) return QA_R(0.0);
    deflection = qa_clamp(deflection, QA_R(-1.0), QA_R(1.0));
    lim = m->angle_limit_deg;
    if (m->angle_from_rates) {
        qa_real maxr = qa_stick_rate_dps(m, axis, QA_R(1.0));
        a = (maxr > 0) ? lim * qa_stick_rate_dps(m, axis, deflection) / maxr : QA_R(0.0);
    } else {
        a = lim * deflection;
    }
    return qa_clamp(a, -lim, lim);
}

/* invert a curve g odd, increasing on [0, 1] with g(1) > 0 normalised: find x with
 * g(x) = target, target in [0, g(1)]; bisection, fixed iteration count */
static qa_real sm_invert(const qa_stick_map *m, int axis, int angle, qa_real target)
{
    qa_real lo = QA_R(0.0), hi = QA_R(1.0);
    int it;
    for (it = 0; it < 60; it++) {
        qa_real mid = QA_R(0.5) * (lo + hi);
        qa_real g = angle ? qa_stick_angle_target_deg(m, axis, mid)
                          : qa_stick_rate_dps(m, axis, mid);
        if (g < target) lo = mid; else hi = mid;
    }
    return QA_R(0.5) * (lo + hi);
}

/* 1 when the rate curve of this axis is a straight line through 0 (so no bisection) */
static int sm_curve_linear(const qa_stick_map *m, int axis)
{
    const qa_rate_curve *c = &m->rates[axis];
    if (c->expo != 0) return 0;
    if (QA_FABS(sm_rate_raw(m, axis, QA_R(1.0))) > m->rate_limit_dps[axis]) return 0;
    if (m->rates_type == QA_RATES_ACTUAL) return c->super_rate <= c->rc_rate;
    return c->super_rate == 0;
}

static int sm_linear_angle(const qa_stick_map *m, int axis)
{
    return !m->angle_from_rates || sm_curve_linear(m, axis);
}

qa_real qa_stick_us_to_angle(const qa_stick_map *m, int axis, qa_real us, unsigned *flags)
{
    qa_real x;
    if (!m || axis < 0 || axis > 1) return QA_R(0.0);
    x = qa_stick_deflection(m, axis, us, flags);
    return (qa_real)m->sign[axis] * qa_stick_angle_target_deg(m, axis, x) * SM_DEG2RAD;
}

qa_real qa_stick_angle_to_us(const qa_stick_map *m, int axis, qa_real angle_rad,
                             unsigned *flags)
{
    qa_real a, lim, x;
    if (!m || axis < 0 || axis > 1) return QA_R(1500.0);
    if (!qa_isfinite(angle_rad)) {
        if (flags) *flags |= (QA_STICK_NAN_ROLL << axis);
        return m->us_mid;
    }
    a = (qa_real)m->sign[axis] * angle_rad * SM_RAD2DEG;
    lim = m->angle_limit_deg;
    if (QA_FABS(a) > lim) {
        a = qa_clamp(a, -lim, lim);
        if (flags) *flags |= (QA_STICK_SAT_ROLL << axis);
    }
    if (sm_linear_angle(m, axis)) {
        x = a / lim;
    } else {
        x = sm_invert(m, axis, 1, QA_FABS(a));
        if (a < 0) x = -x;
    }
    return sm_round_us(qa_stick_deflection_to_us(m, axis, x));
}

qa_real qa_stick_us_to_yaw_rate(const qa_stick_map *m, qa_real us, unsigned *flags)
{
    qa_real x;
    if (!m) return QA_R(0.0);
    x = qa_stick_deflection(m, QA_AXIS_YAW, us, flags);
    return (qa_real)m->sign[QA_AXIS_YAW] * qa_stick_rate_dps(m, QA_AXIS_YAW, x) * SM_DEG2RAD;
}

qa_real qa_stick_yaw_rate_to_us(const qa_stick_map *m, qa_real rate_rad_s, unsigned *flags)
{
    qa_real r, maxr, x;
    if (!m) return QA_R(1500.0);
    if (!qa_isfinite(rate_rad_s)) {
        if (flags) *flags |= QA_STICK_NAN_YAW;
        return m->us_mid;
    }
    r = (qa_real)m->sign[QA_AXIS_YAW] * rate_rad_s * SM_RAD2DEG;
    maxr = qa_stick_rate_dps(m, QA_AXIS_YAW, QA_R(1.0));
    if (QA_FABS(r) > maxr) {
        r = qa_clamp(r, -maxr, maxr);
        if (flags) *flags |= QA_STICK_SAT_YAW;
    }
    if (sm_curve_linear(m, QA_AXIS_YAW)) {
        x = r / maxr; /* linear curve */
    } else {
        x = sm_invert(m, QA_AXIS_YAW, 0, QA_FABS(r));
        if (r < 0) x = -x;
    }
    return sm_round_us(qa_stick_deflection_to_us(m, QA_AXIS_YAW, x));
}

qa_real qa_stick_throttle_fraction(const qa_stick_map *m, qa_real us, unsigned *flags)
{
    if (!m) return QA_R(0.0);
    if (!qa_isfinite(us)) {
        if (flags) *flags |= QA_STICK_NAN_THROTTLE;
        return QA_R(0.0);
    }
    if ((us < m->us_min || us > m->us_max) && flags) *flags |= QA_STICK_SAT_THROTTLE;
    return sm_throttle_fraction(m, us);
}

qa_real qa_stick_us_to_thrust(const qa_stick_map *m, qa_real us, unsigned *flags)
{
    int n;
    if (!m) return QA_R(0.0);
    if (!qa_isfinite(us)) {
        if (flags) *flags |= QA_STICK_NAN_THROTTLE;
        us = m->us_min;
    }
    if ((us < m->us_min || us > m->us_max) && flags) *flags |= QA_STICK_SAT_THROTTLE;
    n = m->thrust_table_len;
    if (n < 2) return sm_param_thrust(m, sm_throttle_fraction(m, us));
    /* outside the measured range: hold the end values */
    if (us <= m->thrust_table_us[0]) return m->thrust_table_n[0];
    if (us >= m->thrust_table_us[n - 1]) return m->thrust_table_n[n - 1];
    return qa_interp_table(m->thrust_table_us, m->thrust_table_n, n, us);
}

qa_real qa_stick_thrust_to_us(const qa_stick_map *m, qa_real thrust_n, unsigned *flags)
{
    int n;
    qa_real us;
    if (!m) return QA_R(1000.0);
    if (!qa_isfinite(thrust_n)) {
        if (flags) *flags |= QA_STICK_NAN_THROTTLE;
        return m->us_min; /* minimum throttle */
    }
    n = m->thrust_table_len;
    if (n < 2) {
        qa_real fmin = sm_param_thrust(m, QA_R(0.0)), fmax = sm_param_thrust(m, QA_R(1.0));
        qa_real t, base;
        if (thrust_n > fmax) {
            if (flags) *flags |= QA_STICK_SAT_THROTTLE;
            return m->us_max;
        }
        if (thrust_n <= fmin) {
            if (thrust_n < fmin && flags) *flags |= QA_STICK_SAT_THROTTLE;
            return m->us_min; /* every us <= min_check gives zero throttle */
        }
        base = QA_POW(thrust_n / m->thrust_max_n, QA_R(1.0) / m->thrust_gamma);
        t = qa_clamp((base - m->thrust_offset) / (QA_R(1.0) - m->thrust_offset),
                     QA_R(0.0), QA_R(1.0));
        us = m->min_check_us + t * (m->us_max - m->min_check_us);
        return qa_clamp(sm_round_us(us), m->us_min, m->us_max);
    }
    if (thrust_n <= m->thrust_table_n[0]) {
        if (thrust_n < m->thrust_table_n[0] && flags) *flags |= QA_STICK_SAT_THROTTLE;
        return qa_clamp(sm_round_us(m->thrust_table_us[0]), m->us_min, m->us_max);
    }
    if (thrust_n >= m->thrust_table_n[n - 1]) {
        if (thrust_n > m->thrust_table_n[n - 1] && flags) *flags |= QA_STICK_SAT_THROTTLE;
        return qa_clamp(sm_round_us(m->thrust_table_us[n - 1]), m->us_min, m->us_max);
    }
    us = qa_interp_table(m->thrust_table_n, m->thrust_table_us, n, thrust_n);
    return qa_clamp(sm_round_us(us), m->us_min, m->us_max);
}

unsigned qa_stick_map_to_rc(const qa_stick_map *m, const qa_stick_setpoint *sp,
                            qa_rc_channels *rc)
{
    unsigned f = 0;
    if (!rc) return 0;
    if (!m || !sp) {
        rc->roll_us = QA_R(1500.0);
        rc->pitch_us = QA_R(1500.0);
        rc->yaw_us = QA_R(1500.0);
        rc->throttle_us = QA_R(1000.0);
        return QA_STICK_NAN_ROLL | QA_STICK_NAN_PITCH | QA_STICK_NAN_YAW | QA_STICK_NAN_THROTTLE;
    }
    rc->roll_us = qa_stick_angle_to_us(m, QA_AXIS_ROLL, sp->roll_rad, &f);
    rc->pitch_us = qa_stick_angle_to_us(m, QA_AXIS_PITCH, sp->pitch_rad, &f);
    rc->yaw_us = qa_stick_yaw_rate_to_us(m, sp->yaw_rate_rad_s, &f);
    rc->throttle_us = qa_stick_thrust_to_us(m, sp->thrust_n, &f);
    return f;
}

unsigned qa_stick_map_from_rc(const qa_stick_map *m, const qa_rc_channels *rc,
                              qa_stick_setpoint *sp)
{
    unsigned f = 0;
    if (!sp) return 0;
    if (!m || !rc) {
        sp->roll_rad = QA_R(0.0);
        sp->pitch_rad = QA_R(0.0);
        sp->yaw_rate_rad_s = QA_R(0.0);
        sp->thrust_n = m ? qa_stick_us_to_thrust(m, m->us_min, 0) : QA_R(0.0);
        return QA_STICK_NAN_ROLL | QA_STICK_NAN_PITCH | QA_STICK_NAN_YAW | QA_STICK_NAN_THROTTLE;
    }
    sp->roll_rad = qa_stick_us_to_angle(m, QA_AXIS_ROLL, rc->roll_us, &f);
    sp->pitch_rad = qa_stick_us_to_angle(m, QA_AXIS_PITCH, rc->pitch_us, &f);
    sp->yaw_rate_rad_s = qa_stick_us_to_yaw_rate(m, rc->yaw_us, &f);
    sp->thrust_n = qa_stick_us_to_thrust(m, rc->throttle_us, &f);
    return f;
}
