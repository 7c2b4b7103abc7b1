/* Betaflight-4.x-like ANGLE mode inner loop and QUADX mixer (structure and constants from
 * Betaflight's source, read for facts only; the code is ours).
 *
 * Facts and where they come from:
 * - pid.h: PTERM_SCALE 0.032029, ITERM_SCALE 0.244381, DTERM_SCALE 0.000529,
 *   FEEDFORWARD_SCALE 0.013754, PID_MIXER_SCALING 1000, PIDSUM_LIMIT 500,
 *   PIDSUM_LIMIT_YAW 400, ITERM_RELAX_SETPOINT_THRESHOLD 40, ITERM_RELAX_CUTOFF_DEFAULT 15,
 *   4.4 defaults PID_ROLL {45,80,40,120}, PID_PITCH {47,84,46,125}, PID_YAW {45,80,0,120};
 *   DTERM_LPF1_DYN_MIN_HZ 75, DTERM_LPF2_HZ 150.
 * - pid_init.c: Kp = PTERM_SCALE*P, Ki = ITERM_SCALE*I, Kd = DTERM_SCALE*D,
 *   Kf = FEEDFORWARD_SCALE*F/100; yaw Ki *= 2.5 (integrated yaw off); angleGain =
 *   PID_LEVEL.P/10; angleFeedforwardGain = PID_LEVEL.F/100; angleEarthRef = /100.
 * - pid.c defaults (4.5+): PID_LEVEL {50,75,75,50}, angle_limit 60, angle_earth_ref 100,
 *   iterm_limit 400; 4.3/4.4 used itermWindupPointPercent 85.
 * - pid.c pidLevel: errorAngle = angleTarget - attitude (deg); angleRate = errorAngle *
 *   angleGain (+ angle feedforward); plus earth-ref coupling: roll += yawSetpoint *
 *   (-sin(pitchTarget)) * earthRef, pitch += yawSetpoint * sin(rollTarget) * earthRef, and
 *   the yaw setpoint is scaled by cos(earthRef * max(|rollTarget|, |pitchTarget|));
 *   then a PT3 at ATTITUDE_CUTOFF_HZ 50. (These are the FLU kinematics of a yaw about the
 *   world vertical, omega_body = R^T (0, 0, psi-dot), another check of the signs.)
 * - pid.c pidController: errorRate = setpoint - gyro; P = Kp*error; I = constrain(I +
 *   Ki*dT*itermError, +-itermLimit) with dT attenuated by clamp((1 - motorMixRange) /
 *   (1 - windup/100), 0, 1); D = Kd * -(dtermGyro - previous) * pidFrequency, D on
 *   measurement through the D-term low-pass filters; Sum = P + I + D + F.
 * - pid.c applyItermRelax (setpoint type, roll/pitch): hpf = |sp - pt1(sp)| with the
 *   relax cutoff; itermError *= max(0, 1 - hpf/40).
 * - filter.c: pt1 gain = w/(w + 1), w = 2 pi f dT; pt3 runs three pt1 stages with the
 *   cutoff raised by 1/sqrt(2^(1/3) - 1) = 1.961459 so the -3 dB point stays at f.
 * - mixer.c mixTable: scaled = constrain(PIDsum, +-pidsum_limit) / 1000, yaw negated
 *   unless yaw_motors_reversed; mix_i = roll*T.roll + pitch*T.pitch + yaw*T.yaw with the
 *   QUADX table of mixer_init.c; motorMixRange = max - min (both start at 0).
 *   applyMixerAdjustment (legacy mixer): without airmode and throttle < 0.5 the authority
 *   is scaled by 0.5 + throttle (50 % at zero throttle); if motorMixRange > 1 the mix is
 *   divided by it; then throttle = constrain(throttle, -min, 1 - max) so no motor clips.
 *   applyMixToMotors: motor = motorOutputMin + range * (mix + throttle), clamped.
 * - mixer_init.c / motor endpoints: idle output = dshot_idle_value/10000 of the range
 *   (default 550 -> 5.5 %); motor_output_limit 100 %.
 * - fc/core.c processRx: throttleStatus == THROTTLE_LOW (rcData[THROTTLE] < min_check)
 *   and airmode not activated -> pidSetItermReset(true); stabilisation stays on with the
 *   default pid_at_min_throttle.
 * - fc/rc.c (rc smoothing): Betaflight smooths setpoints and throttle with a PT3 whose
 *   auto cutoff is rx_rate * 1.5 / (1 + factor/10) (e.g. factor 30: 75 Hz at 200 Hz MSP). */
#include "quadadrc/betaflight_like.h"
#include "quadadrc/rigid_body.h"

#define BF_RAD2DEG (QA_R(180.0) / QA_PI)
#define BF_DEG2RAD (QA_PI / QA_R(180.0))
#define BF_PT3_CORRECTION QA_R(1.961459177)

/* Betaflight QUADX mixer (mixer_init.c), columns roll, pitch, yaw, motor order RR, FR, RL, FL */
static const qa_real bf_quadx[4][3] = {
    { QA_R(-1.0), QA_R(1.0), QA_R(-1.0) },   /* 0 rear-right  CW  */
    { QA_R(-1.0), QA_R(-1.0), QA_R(1.0) },   /* 1 front-right CCW */
    { QA_R(1.0), QA_R(1.0), QA_R(1.0) },     /* 2 rear-left   CCW */
    { QA_R(1.0), QA_R(-1.0), QA_R(-1.0) },   /* 3 front-left  CW  */
};

static qa_real bf_pt1_gain(qa_real f_hz, qa_real dt)
{
    qa_real w;
    if (!(f_hz > 0)) return QA_R(1.0); /* off: pass-through */
    w = QA_R(2.0) * QA_PI * f_hz * dt;
    return w / (w + QA_R(1.0));
}

static qa_real bf_pt3(qa_real s[3], qa_real g, qa_real x)
{
    return qa_pt1(&s[2], g, qa_pt1(&s[1], g, qa_pt1(&s[0], g, x)));
}

void qa_bf_params_default(qa_bf_params *p)
{
    if (!p) return;
    p->loop_hz = QA_R(4000.0);
    qa_stick_map_default(&p->sticks);
    p->pid_p[0] = QA_R(45.0); p->pid_p[1] = QA_R(47.0); p->pid_p[2] = QA_R(45.0);
    p->pid_i[0] = QA_R(80.0); p->pid_i[1] = QA_R(84.0); p->pid_i[2] = QA_R(80.0);
    p->pid_d[0] = QA_R(40.0); p->pid_d[1] = QA_R(46.0); p->pid_d[2] = QA_R(0.0);
    p->pid_f_yaw = QA_R(0.0);
    p->angle_strength = QA_R(50.0);
    p->angle_feedforward = QA_R(0.0);
    p->angle_ff_lpf_hz = QA_R(2.0);
    p->angle_earth_ref = QA_R(100.0);
    p->attitude_lpf_hz = QA_R(50.0);
    p->iterm_limit = QA_R(400.0);
    p->iterm_windup = QA_R(85.0);
    p->iterm_relax = 1;
    p->iterm_relax_cutoff_hz = QA_R(15.0);
    p->iterm_relax_threshold_dps = QA_R(40.0);
    p->pidsum_limit = QA_R(500.0);
    p->pidsum_limit_yaw = QA_R(400.0);
    p->gyro_lpf1_hz = QA_R(250.0);
    p->gyro_lpf2_hz = QA_R(500.0);
    p->dterm_lpf1_hz = QA_R(75.0);
    p->dterm_lpf2_hz = QA_R(150.0);
    p->rc_smoothing_hz = QA_R(0.0);
    p->motor_idle = QA_R(0.055);
    p->motor_max = QA_R(1.0);
    p->airmode = 0;
}

static int bf_cutoff_ok(qa_real f, qa_real loop_hz)
{
    return qa_isfinite(f) && f >= 0 && f < QA_R(0.5) * loop_hz;
}

static qa_status bf_validate(const qa_bf_params *p)
{
    int a;
    qa_status s;
    if (!qa_isfinite(p->loop_hz)) return QA_ERR_NONFINITE;
    if (!(p->loop_hz >= QA_R(100.0)) || p->loop_hz > QA_R(100000.0)) return QA_ERR_DT;
    s = qa_stick_map_validate(&p->sticks);
    if (s != QA_OK) return s;
    for (a = 0; a < 3; a++) {
        if (!qa_isfinite(p->pid_p[a]) || !qa_isfinite(p->pid_i[a]) || !qa_isfinite(p->pid_d[a]))
            return QA_ERR_NONFINITE;
        /* PID_GAIN_MAX 250 */
        if (p->pid_p[a] < 0 || p->pid_i[a] < 0 || p->pid_d[a] < 0 ||
            p->pid_p[a] > QA_R(250.0) || p->pid_i[a] > QA_R(250.0) || p->pid_d[a] > QA_R(250.0))
            return QA_ERR_PARAM;
    }
    if (!qa_isfinite(p->pid_f_yaw) || !qa_isfinite(p->angle_strength) ||
        !qa_isfinite(p->angle_feedforward) || !qa_isfinite(p->angle_earth_ref) ||
        !qa_isfinite(p->iterm_limit) || !qa_isfinite(p->iterm_windup) ||
        !qa_isfinite(p->iterm_relax_threshold_dps) || !qa_isfinite(p->pidsum_limit) ||
        !qa_isfinite(p->pidsum_limit_yaw) || !qa_isfinite(p->motor_idle) ||
        !qa_isfinite(p->motor_max) || !qa_isfinite(p->iterm_relax_cutoff_hz) ||
        !qa_isfinite(p->angle_ff_lpf_hz))
        return QA_ERR_NONFINITE;
    if (p->pid_f_yaw < 0 || p->pid_f_yaw > QA_R(1000.0)) return QA_ERR_PARAM; /* F_GAIN_MAX */
    if (p->angle_strength < 0 || p->angle_strength > QA_R(200.0)) return QA_ERR_PARAM;
    if (p->angle_feedforward < 0 || p->angle_feedforward > QA_R(200.0)) return QA_ERR_PARAM;
    if (p->angle_earth_ref < 0 || p->angle_earth_ref > QA_R(100.0)) return QA_ERR_PARAM;
    if (!bf_cutoff_ok(p->attitude_lpf_hz, p->loop_hz) ||
        !bf_cutoff_ok(p->gyro_lpf1_hz, p->loop_hz) || !bf_cutoff_ok(p->gyro_lpf2_hz, p->loop_hz) ||
        !bf_cutoff_ok(p->dterm_lpf1_hz, p->loop_hz) ||
        !bf_cutoff_ok(p->dterm_lpf2_hz, p->loop_hz) ||
        !bf_cutoff_ok(p->rc_smoothing_hz, p->loop_hz) ||
        !bf_cutoff_ok(p->angle_ff_lpf_hz, p->loop_hz))
        return QA_ERR_PARAM;
    if (p->angle_feedforward > 0 && !(p->angle_ff_lpf_hz > 0)) return QA_ERR_PARAM;
    if (!(p->iterm_limit > 0)) return QA_ERR_PARAM;
    if (!(p->iterm_windup > 0) || p->iterm_windup > QA_R(100.0)) return QA_ERR_PARAM;
    if (p->iterm_relax != 0 && p->iterm_relax != 1) return QA_ERR_PARAM;
    if (p->iterm_relax && (!(p->iterm_relax_cutoff_hz > 0) ||
                           !bf_cutoff_ok(p->iterm_relax_cutoff_hz, p->loop_hz) ||
                           !(p->iterm_relax_threshold_dps > 0)))
        return QA_ERR_PARAM;
    /* PIDSUM_LIMIT_MIN 100, PIDSUM_LIMIT_MAX 1000 */
    if (p->pidsum_limit < QA_R(100.0) || p->pidsum_limit > QA_R(1000.0) ||
        p->pidsum_limit_yaw < QA_R(100.0) || p->pidsum_limit_yaw > QA_R(1000.0))
        return QA_ERR_PARAM;
    if (p->motor_idle < 0 || !(p->motor_idle < QA_R(0.5))) return QA_ERR_PARAM;
    if (!(p->motor_max > p->motor_idle) || p->motor_max > QA_R(1.0)) return QA_ERR_PARAM;
    if (p->airmode != 0 && p->airmode != 1) return QA_ERR_PARAM;
    return QA_OK;
}

void qa_bf_reset(qa_bf *bf)
{
    int a, k;
    if (!bf) return;
    bf->primed = 0;
    for (a = 0; a < 3; a++) {
        bf->gyro1[a] = bf->gyro2[a] = bf->dterm1[a] = bf->dterm2[a] = QA_R(0.0);
        bf->prev_dterm[a] = bf->iterm[a] = bf->relax_lpf[a] = QA_R(0.0);
        for (k = 0; k < 2; k++) bf->att_pt3[k][a] = bf->aff_pt3[k][a] = QA_R(0.0);
        for (k = 0; k < 4; k++) bf->rc_pt3[k][a] = QA_R(0.0);
    }
    bf->prev_angle_target[0] = bf->prev_angle_target[1] = QA_R(0.0);
    bf->prev_yaw_sp = QA_R(0.0);
    for (k = 0; k < 5; k++) bf->last_meas[k] = QA_R(0.0);
    bf->motor_mix_range = QA_R(0.0);
}

qa_status qa_bf_init(qa_bf *bf, const qa_bf_params *p)
{
    qa_status s;
    int a;
    if (!bf || !p) return QA_ERR_NULL;
    s = bf_validate(p);
    if (s != QA_OK) return s;
    bf->p = *p;
    bf->dt = QA_R(1.0) / p->loop_hz;
    for (a = 0; a < 3; a++) {
        bf->kp[a] = QA_BF_PTERM_SCALE * p->pid_p[a];
        bf->ki[a] = QA_BF_ITERM_SCALE * p->pid_i[a];
        bf->kd[a] = QA_BF_DTERM_SCALE * p->pid_d[a];
    }
    bf->ki[2] *= QA_R(2.5); /* pid_init.c: yaw Ki x2.5 without integrated yaw */
    bf->kf_yaw = QA_BF_FEEDFORWARD_SCALE * p->pid_f_yaw / QA_R(100.0);
    bf->g_gyro1 = bf_pt1_gain(p->gyro_lpf1_hz, bf->dt);
    bf->g_gyro2 = bf_pt1_gain(p->gyro_lpf2_hz, bf->dt);
    bf->g_dterm1 = bf_pt1_gain(p->dterm_lpf1_hz, bf->dt);
    bf->g_dterm2 = bf_pt1_gain(p->dterm_lpf2_hz, bf->dt);
    bf->g_att = bf_pt1_gain(p->attitude_lpf_hz * BF_PT3_CORRECTION, bf->dt);
    bf->g_aff = bf_pt1_gain(p->angle_ff_lpf_hz * BF_PT3_CORRECTION, bf->dt);
    bf->g_rc = bf_pt1_gain(p->rc_smoothing_hz * BF_PT3_CORRECTION, bf->dt);
    bf->g_relax = bf_pt1_gain(p->iterm_relax_cutoff_hz, bf->dt);
    qa_bf_reset(bf);
    return QA_OK;
}

qa_real qa_bf_dt(const qa_bf *bf)
{
    return bf ? bf->dt : QA_R(0.0);
}

unsigned qa_bf_mix(const qa_bf_params *p, const qa_real pid_sum[3], qa_real throttle,
                   qa_real motor[4], qa_real *throttle_out, qa_real *mix_range)
{
    unsigned f = 0;
    qa_real s[3], mix[4], mmax = QA_R(0.0), mmin = QA_R(0.0), range, trans, norm;
    int i, a;
    if (!p || !motor) return 0;
    for (a = 0; a < 3; a++) {
        qa_real lim = (a == 2) ? p->pidsum_limit_yaw : p->pidsum_limit;
        qa_real v = (pid_sum && qa_isfinite(pid_sum[a])) ? pid_sum[a] : QA_R(0.0);
        if (QA_FABS(v) > lim) f |= QA_BF_PIDSUM_LIMITED;
        s[a] = qa_clamp(v, -lim, lim) / QA_BF_PID_MIXER_SCALING;
    }
    s[2] = -s[2]; /* mixer.c: yaw PID negated unless yaw_motors_reversed */
    if (!qa_isfinite(throttle)) throttle = QA_R(0.0);
    throttle = qa_clamp(throttle, QA_R(0.0), QA_R(1.0));
    for (i = 0; i < 4; i++) {
        mix[i] = s[0] * bf_quadx[i][0] + s[1] * bf_quadx[i][1] + s[2] * bf_quadx[i][2];
        if (mix[i] > mmax) mmax = mix[i];
        else if (mix[i] < mmin) mmin = mix[i];
    }
    range = mmax - mmin;
    trans = QA_R(1.0);
    if (!p->airmode && throttle < QA_R(0.5)) trans = QA_R(0.5) + throttle;
    norm = (range > QA_R(1.0)) ? trans / range : trans;
    if (range > QA_R(1.0)) f |= QA_BF_MIX_SATURATED;
    throttle = qa_clamp(throttle, -mmin * norm, QA_R(1.0) - mmax * norm);
    for (i = 0; i < 4; i++) {
        qa_real u = mix[i] * norm + throttle;
        qa_real m = p->motor_idle + (p->motor_max - p->motor_idle) * u;
        motor[i] = qa_clamp(m, p->motor_idle, p->motor_max);
    }
    if (throttle_out) *throttle_out = throttle;
    if (mix_range) *mix_range = range;
    return f;
}

qa_status qa_bf_euler_from_quat(const qa_real q[4], qa_real *roll, qa_real *pitch,
                                qa_real *yaw)
{
    /* the plant's ZYX angles: eta = (psi, theta, phi) */
    qa_real eta[3] = { 0 };
    qa_status st = q ? qa_quat_to_eta(q, eta) : QA_ERR_NULL;
    if (st == QA_ERR_PARAM) st = QA_ERR_NONFINITE; /* zero or overflowing norm */
    if (roll) *roll = eta[2];
    if (pitch) *pitch = eta[1];
    if (yaw) *yaw = eta[0];
    return st;
}

static int bf_state_finite(const qa_bf *bf)
{
    int a, k;
    for (a = 0; a < 3; a++) {
        if (!qa_isfinite(bf->gyro1[a]) || !qa_isfinite(bf->gyro2[a]) ||
            !qa_isfinite(bf->dterm1[a]) || !qa_isfinite(bf->dterm2[a]) ||
            !qa_isfinite(bf->prev_dterm[a]) || !qa_isfinite(bf->iterm[a]) ||
            !qa_isfinite(bf->relax_lpf[a]))
            return 0;
        for (k = 0; k < 2; k++)
            if (!qa_isfinite(bf->att_pt3[k][a]) || !qa_isfinite(bf->aff_pt3[k][a])) return 0;
        for (k = 0; k < 4; k++)
            if (!qa_isfinite(bf->rc_pt3[k][a])) return 0;
    }
    return qa_isfinite(bf->prev_yaw_sp) && qa_isfinite(bf->motor_mix_range) &&
           qa_isfinite(bf->prev_angle_target[0]) && qa_isfinite(bf->prev_angle_target[1]);
}

static void bf_fill3(qa_real s[3], qa_real v)
{
    s[0] = s[1] = s[2] = v;
}

unsigned qa_bf_step(qa_bf *bf, const qa_rc_channels *rc, const qa_bf_measurement *meas,
                    qa_bf_output *out)
{
    const qa_bf_params *p;
    qa_bf_output o;
    qa_rc_channels rcs;
    qa_real m[5], gyro_dps[3], sp[3], target[2], yaw_sp, thr, x, thr_us, dterm_in, err;
    qa_real earth, cosv, maxabs;
    unsigned sflags = 0;
    int a, k, iterm_reset;

    if (!bf || !out) return 0;
    p = &bf->p;
    o.flags = 0;
    if (!bf_state_finite(bf)) {
        qa_bf_reset(bf);
        o.flags |= QA_BF_STATE_RESET;
    }

    /* ---- RC -> angle targets, yaw rate, throttle (fc/rc.c, through stick_map) ---- */
    if (rc) {
        rcs = *rc;
    } else {
        rcs.roll_us = rcs.pitch_us = rcs.yaw_us = p->sticks.us_mid;
        rcs.throttle_us = p->sticks.us_min;
        o.flags |= QA_BF_NONFINITE_RC;
    }
    x = qa_stick_deflection(&p->sticks, QA_AXIS_ROLL, rcs.roll_us, &sflags);
    target[0] = (qa_real)p->sticks.sign[0] * qa_stick_angle_target_deg(&p->sticks, 0, x);
    x = qa_stick_deflection(&p->sticks, QA_AXIS_PITCH, rcs.pitch_us, &sflags);
    target[1] = (qa_real)p->sticks.sign[1] * qa_stick_angle_target_deg(&p->sticks, 1, x);
    yaw_sp = qa_stick_us_to_yaw_rate(&p->sticks, rcs.yaw_us, &sflags) * BF_RAD2DEG;
    thr = qa_stick_throttle_fraction(&p->sticks, rcs.throttle_us, &sflags);
    thr_us = qa_isfinite(rcs.throttle_us) ? rcs.throttle_us : p->sticks.us_min;
    if (sflags & (QA_STICK_NAN_ROLL | QA_STICK_NAN_PITCH | QA_STICK_NAN_YAW |
                  QA_STICK_NAN_THROTTLE))
        o.flags |= QA_BF_NONFINITE_RC;

    /* ---- measurements: hold the last finite value of each component ---- */
    if (meas) {
        m[0] = meas->roll_rad; m[1] = meas->pitch_rad;
        m[2] = meas->gyro_rad_s[0]; m[3] = meas->gyro_rad_s[1]; m[4] = meas->gyro_rad_s[2];
    } else {
        for (k = 0; k < 5; k++) m[k] = bf->last_meas[k];
        o.flags |= QA_BF_NONFINITE_MEAS;
    }
    for (k = 0; k < 5; k++) {
        if (!qa_isfinite(m[k]) || QA_FABS(m[k]) > QA_R(1.0e6)) {
            m[k] = bf->last_meas[k];
            o.flags |= QA_BF_NONFINITE_MEAS;
        }
        bf->last_meas[k] = m[k];
    }

    /* ---- prime filters on the first step so nothing starts with a jump ---- */
    if (!bf->primed) {
        for (a = 0; a < 3; a++) {
            qa_real g = m[2 + a] * BF_RAD2DEG;
            bf->gyro1[a] = bf->gyro2[a] = bf->dterm1[a] = bf->dterm2[a] = g;
            bf->prev_dterm[a] = g;
        }
        bf_fill3(bf->rc_pt3[0], target[0]);
        bf_fill3(bf->rc_pt3[1], target[1]);
        bf_fill3(bf->rc_pt3[2], yaw_sp);
        bf_fill3(bf->rc_pt3[3], thr);
        bf->prev_angle_target[0] = target[0];
        bf->prev_angle_target[1] = target[1];
        bf->prev_yaw_sp = yaw_sp;
        bf->primed = 1;
    }

    /* ---- rc smoothing (PT3), when enabled ---- */
    if (p->rc_smoothing_hz > 0) {
        target[0] = bf_pt3(bf->rc_pt3[0], bf->g_rc, target[0]);
        target[1] = bf_pt3(bf->rc_pt3[1], bf->g_rc, target[1]);
        yaw_sp = bf_pt3(bf->rc_pt3[2], bf->g_rc, yaw_sp);
        thr = bf_pt3(bf->rc_pt3[3], bf->g_rc, thr);
    }

    /* ---- angle mode (pid.c pidLevel) ---- */
    earth = p->angle_earth_ref / QA_R(100.0);
    for (a = 0; a < 2; a++) {
        qa_real cur = m[a] * BF_RAD2DEG;
        qa_real rate = (target[a] - cur) * (p->angle_strength / QA_R(10.0));
        if (p->angle_feedforward > 0) {
            qa_real d = (target[a] - bf->prev_angle_target[a]) * p->loop_hz;
            rate += bf_pt3(bf->aff_pt3[a], bf->g_aff, d * p->angle_feedforward / QA_R(100.0));
        }
        if (earth > 0) {
            /* roll += yaw * -sin(pitch target); pitch += yaw * sin(roll target) */
            qa_real other = target[a == 0 ? 1 : 0] * BF_DEG2RAD;
            qa_real sn = QA_SIN(other);
            rate += yaw_sp * (a == 0 ? -sn : sn) * earth;
        }
        if (p->attitude_lpf_hz > 0) rate = bf_pt3(bf->att_pt3[a], bf->g_att, rate);
        sp[a] = rate;
        bf->prev_angle_target[a] = target[a];
    }
    sp[2] = yaw_sp;
    if (earth > 0) {
        maxabs = QA_FABS(target[0]) > QA_FABS(target[1]) ? QA_FABS(target[0]) : QA_FABS(target[1]);
        cosv = QA_COS(earth * maxabs * BF_DEG2RAD);
        sp[2] *= cosv;
    }

    /* ---- rate PIDs (pid.c pidController), degrees per second throughout ---- */
    iterm_reset = (!p->airmode && thr_us < p->sticks.min_check_us);
    if (iterm_reset) o.flags |= QA_BF_ITERM_RESET;
    {
        qa_real dyn = bf->dt;
        if (p->iterm_windup < QA_R(100.0)) {
            qa_real inv = QA_R(1.0) / (QA_R(1.0) - p->iterm_windup / QA_R(100.0));
            dyn *= qa_clamp((QA_R(1.0) - bf->motor_mix_range) * inv, QA_R(0.0), QA_R(1.0));
        }
        for (a = 0; a < 3; a++) {
            qa_real ierr, P, D, F = QA_R(0.0);
            gyro_dps[a] = qa_pt1(&bf->gyro2[a], bf->g_gyro2,
                                 qa_pt1(&bf->gyro1[a], bf->g_gyro1, m[2 + a] * BF_RAD2DEG));
            err = sp[a] - gyro_dps[a];
            ierr = err;
            if (p->iterm_relax && a < 2) {
                qa_real lpf = qa_pt1(&bf->relax_lpf[a], bf->g_relax, sp[a]);
                qa_real hpf = QA_FABS(sp[a] - lpf);
                qa_real fac = QA_R(1.0) - hpf / p->iterm_relax_threshold_dps;
                ierr *= (fac > 0) ? fac : QA_R(0.0);
            }
            P = bf->kp[a] * err;
            if (iterm_reset) {
                bf->iterm[a] = QA_R(0.0);
            } else {
                bf->iterm[a] = qa_clamp(bf->iterm[a] + bf->ki[a] * dyn * ierr,
                                        -p->iterm_limit, p->iterm_limit);
            }
            dterm_in = qa_pt1(&bf->dterm2[a], bf->g_dterm2,
                              qa_pt1(&bf->dterm1[a], bf->g_dterm1, gyro_dps[a]));
            D = bf->kd[a] * (-(dterm_in - bf->prev_dterm[a]) * p->loop_hz);
            bf->prev_dterm[a] = dterm_in;
            if (a == 2 && bf->kf_yaw > 0) F = bf->kf_yaw * (sp[2] - bf->prev_yaw_sp) * p->loop_hz;
            o.pid_sum[a] = P + bf->iterm[a] + D + F;
            o.iterm[a] = bf->iterm[a];
            o.rate_setpoint_dps[a] = sp[a];
        }
        bf->prev_yaw_sp = sp[2];
    }

    /* ---- mixer ---- */
    o.flags |= qa_bf_mix(p, o.pid_sum, thr, o.motor, &o.throttle, &o.motor_mix_range);
    bf->motor_mix_range = o.motor_mix_range;
    for (k = 0; k < 4; k++)
        if (!qa_isfinite(o.motor[k])) { o.motor[k] = p->motor_idle; o.flags |= QA_BF_STATE_RESET; }
    o.angle_target_deg[0] = target[0];
    o.angle_target_deg[1] = target[1];
    o.stick_flags = sflags;
    *out = o;
    return o.flags;
}
