/* Control laws: eqs. (12), (13), (23)–(25), (32), the CT baseline (§5), RED and PID. */
#include "quadadrc/control.h"

#define QA_BIG QA_R(1e9)

static qa_real finite_or(qa_real v, qa_real fallback)
{
    return qa_isfinite(v) ? v : fallback;
}

int qa_adrc_z_check(const qa_adrc_z_params *p)
{
    if (!p) return QA_ERR_NULL;
    if (!qa_isfinite(p->mass_kg) || !qa_isfinite(p->k0z) || !qa_isfinite(p->k1z) ||
        !qa_isfinite(p->thrust_min_n) || !qa_isfinite(p->thrust_max_n) || !qa_isfinite(p->tilt_cos_min))
        return QA_ERR_NONFINITE;
    if (p->mass_kg <= 0) return QA_ERR_PARAM;
    if (p->k0z <= 0 || p->k1z <= 0) return QA_ERR_NOT_HURWITZ;
    if (p->thrust_min_n < 0 || p->thrust_max_n <= p->thrust_min_n) return QA_ERR_PARAM;
    if (p->tilt_cos_min <= 0 || p->tilt_cos_min >= 1) return QA_ERR_PARAM;
    return QA_OK;
}

void qa_thrust_from_uz(const qa_adrc_z_params *p, qa_real u_z, qa_real theta, qa_real phi,
                       qa_adrc_z_out *out)
{
    qa_real c, tilt, f;
    theta = finite_or(theta, 0);
    phi = finite_or(phi, 0);
    u_z = qa_clamp(finite_or(u_z, 0), -QA_BIG, QA_BIG);
    tilt = QA_COS(theta) * QA_COS(phi);
    c = tilt < p->tilt_cos_min ? p->tilt_cos_min : tilt; /* singular at cθcφ = 0: degrade, never divide by 0 */
    f = p->mass_kg * u_z / c;                       /* eq. (12): F = m u_z / (cθ cφ) */
    out->u_z = u_z;
    out->thrust_n = qa_clamp(f, p->thrust_min_n, p->thrust_max_n);
    out->saturated = (out->thrust_n != f);
    out->u_z_applied = tilt * out->thrust_n / p->mass_kg; /* (3): what the drone gets, guard or not */
}

void qa_adrc_z(const qa_adrc_z_params *p, const qa_real ref[3], qa_real z, qa_real z_hat2,
               qa_real z_hat3, qa_real theta, qa_real phi, qa_adrc_z_out *out)
{
    qa_real zr = finite_or(ref[0], z), vr = finite_or(ref[1], 0), ar = finite_or(ref[2], 0);
    qa_real u;
    z = finite_or(z, zr);
    /* eq. (12): u_z = z̈* − k1z (ẑ2 − ż*) − k0z (z − z*) − ẑ3 */
    u = ar - p->k1z * (finite_or(z_hat2, vr) - vr) - p->k0z * (z - zr) - finite_or(z_hat3, -QA_G);
    qa_thrust_from_uz(p, u, theta, phi, out);
}

int qa_adrc_xy_check(const qa_adrc_xy_params *p)
{
    if (!p) return QA_ERR_NULL;
    if (!qa_all_finite(p->k0, 2) || !qa_all_finite(p->k1, 2) || !qa_isfinite(p->angle_max_rad) ||
        !qa_isfinite(p->u_z_min))
        return QA_ERR_NONFINITE;
    if (p->k0[0] <= 0 || p->k0[1] <= 0 || p->k1[0] <= 0 || p->k1[1] <= 0) return QA_ERR_NOT_HURWITZ;
    if (p->angle_max_rad <= 0 || p->angle_max_rad >= QA_R(1.5)) return QA_ERR_PARAM;
    if (p->u_z_min <= 0) return QA_ERR_PARAM;
    return QA_OK;
}

void qa_angle_references(qa_real u_x, qa_real u_y, qa_real u_z, qa_real psi,
                         qa_real *theta_ref, qa_real *phi_ref)
{
    qa_real cp = QA_COS(psi), sp = QA_SIN(psi);
    qa_real a = (u_x * cp + u_y * sp) / u_z;
    *theta_ref = QA_ATAN(a);                                                /* eq. (24) */
    /* cos θ* = cos(atan a) = 1 / sqrt(1 + a²) */
    *phi_ref = QA_ATAN((u_x * sp - u_y * cp) / (u_z * QA_SQRT(QA_R(1.0) + a * a))); /* eq. (25) */
}

void qa_xy_accel_from_angles(qa_real theta, qa_real phi, qa_real psi, qa_real u_z,
                             qa_real *u_x, qa_real *u_y)
{
    /* eq. (13): [ẍ; ÿ] = u_z M(ψ) [tan θ; tan φ / cos θ], M = [[cψ, sψ], [sψ, −cψ]] */
    qa_real cp = QA_COS(psi), sp = QA_SIN(psi);
    qa_real a = QA_TAN(theta), b = QA_TAN(phi) / QA_COS(theta);
    *u_x = u_z * (cp * a + sp * b);
    *u_y = u_z * (sp * a - cp * b);
}

void qa_xy_angles_saturated(const qa_adrc_xy_params *p, const qa_real u[2], qa_real u_z,
                            qa_real psi, qa_adrc_xy_out *out)
{
    qa_real th, ph, ths, phs;
    out->u[0] = qa_clamp(finite_or(u[0], 0), -QA_BIG, QA_BIG);
    out->u[1] = qa_clamp(finite_or(u[1], 0), -QA_BIG, QA_BIG);
    u_z = finite_or(u_z, p->u_z_min);
    if (u_z < p->u_z_min) u_z = p->u_z_min; /* (24)–(25) singular at u_z = 0 */
    psi = finite_or(psi, 0);
    qa_angle_references(out->u[0], out->u[1], u_z, psi, &th, &ph);
    ths = qa_clamp(th, -p->angle_max_rad, p->angle_max_rad);
    phs = qa_clamp(ph, -p->angle_max_rad, p->angle_max_rad);
    out->saturated = (ths != th) || (phs != ph);
    out->theta_ref = ths;
    out->phi_ref = phs;
    if (out->saturated) {
        qa_xy_accel_from_angles(ths, phs, psi, u_z, &out->u_applied[0], &out->u_applied[1]);
    } else { /* (13) ∘ (24)–(25) is the identity: skip the round trip */
        out->u_applied[0] = out->u[0];
        out->u_applied[1] = out->u[1];
    }
}

void qa_adrc_xy(const qa_adrc_xy_params *p, const qa_real ref_pos[2], const qa_real ref_vel[2],
                const qa_real ref_acc[2], const qa_real q[2], const qa_real vel_hat[2],
                const qa_real xi_hat[2], qa_real u_z, qa_real psi, qa_adrc_xy_out *out)
{
    qa_real u[2];
    int i;
    for (i = 0; i < 2; i++) {
        qa_real qr = finite_or(ref_pos[i], 0), vr = finite_or(ref_vel[i], 0);
        qa_real qi = finite_or(q[i], qr);
        /* eq. (23): u = q̈* − K1 (q̂̇ − q̇*) − K0 (q − q*) − ξ̂ */
        u[i] = finite_or(ref_acc[i], 0) - p->k1[i] * (finite_or(vel_hat[i], vr) - vr)
               - p->k0[i] * (qi - qr) - finite_or(xi_hat[i], 0);
    }
    qa_xy_angles_saturated(p, u, u_z, psi, out);
}

int qa_adrc_att_check(const qa_adrc_att_params *p)
{
    if (!p) return QA_ERR_NULL;
    if (!qa_isfinite(p->k0) || !qa_isfinite(p->k1) || !qa_isfinite(p->tau_max)) return QA_ERR_NONFINITE;
    if (p->k0 <= 0 || p->k1 <= 0) return QA_ERR_NOT_HURWITZ;
    if (p->tau_max <= 0) return QA_ERR_PARAM;
    return QA_OK;
}

qa_real qa_adrc_attitude(const qa_adrc_att_params *p, qa_real err, qa_real err_rate_hat,
                         qa_real gamma_hat)
{
    /* eq. (32): τ = −K1η η̂2 − K0η η1 − η̂3 */
    qa_real tau = -p->k1 * finite_or(err_rate_hat, 0) - p->k0 * finite_or(err, 0) - finite_or(gamma_hat, 0);
    return qa_clamp(finite_or(tau, 0), -p->tau_max, p->tau_max);
}

int qa_ct_gains_from_L(qa_real L, qa_ct_params *p)
{
    if (!p) return QA_ERR_NULL;
    if (!qa_isfinite(L)) return QA_ERR_NONFINITE;
    if (L <= 0) return QA_ERR_PARAM;
    p->k1 = QA_R(7.0) * QA_POW(L, QA_R(2.0) / QA_R(3.0));
    p->k2 = QA_R(5.0) * QA_SQRT(L);
    p->k3 = QA_R(2.3) * L;
    p->k4 = QA_R(1.1) * L;
    return QA_OK;
}

int qa_ct_check(const qa_ct_params *p)
{
    if (!p) return QA_ERR_NULL;
    if (!qa_isfinite(p->k1) || !qa_isfinite(p->k2) || !qa_isfinite(p->k3) || !qa_isfinite(p->k4) ||
        !qa_isfinite(p->nu_max) || !qa_isfinite(p->out_max))
        return QA_ERR_NONFINITE;
    /* CT stability needs k3 > k4 > 0 and positive k1, k2 (Torres-González et al. 2017) */
    if (p->k1 <= 0 || p->k2 <= 0 || p->k4 <= 0 || p->k3 <= p->k4) return QA_ERR_PARAM;
    if (p->nu_max <= 0 || p->out_max <= 0) return QA_ERR_PARAM;
    return QA_OK;
}

qa_real qa_ct_step(const qa_ct_params *p, qa_ct_state *s, qa_real sigma, qa_real sigma_dot,
                   qa_real ff, qa_real dt)
{
    qa_real v;
    sigma = qa_clamp(finite_or(sigma, 0), -QA_BIG, QA_BIG);
    sigma_dot = qa_clamp(finite_or(sigma_dot, 0), -QA_BIG, QA_BIG);
    if (!qa_isfinite(s->nu)) s->nu = 0;
    /* §5: v = r̈* − k1⌈σ⌋^(1/3) − k2⌈σ̇⌋^(1/2) + ν */
    v = finite_or(ff, 0) - p->k1 * qa_spow(sigma, QA_R(1.0) / QA_R(3.0))
        - p->k2 * qa_spow(sigma_dot, QA_R(0.5)) + s->nu;
    /* ν̇ = −k3⌈σ⌋^0 − k4⌈σ̇⌋^0 */
    if (qa_isfinite(dt) && dt > 0)
        s->nu = qa_clamp(s->nu + dt * (-p->k3 * qa_sign(sigma) - p->k4 * qa_sign(sigma_dot)),
                         -p->nu_max, p->nu_max);
    return qa_clamp(finite_or(v, 0), -p->out_max, p->out_max);
}

void qa_red_init(qa_red *d, qa_real L)
{
    d->L = (qa_isfinite(L) && L > 0) ? L : QA_R(1.0);
    d->z0 = 0; d->z1 = 0; d->started = 0;
}

qa_real qa_red_step(qa_red *d, qa_real f, qa_real dt)
{
    qa_real e;
    if (!qa_isfinite(f)) return d->z1;
    if (!d->started) { d->z0 = f; d->z1 = 0; d->started = 1; return 0; }
    if (!qa_isfinite(dt) || dt <= 0) return d->z1;
    e = d->z0 - f;
    /* Levant 1998: ż0 = −λ1 L^(1/2) ⌈e⌋^(1/2) + z1, ż1 = −λ0 L ⌈e⌋^0, λ1 = 1.5, λ0 = 1.1 */
    d->z0 += dt * (-QA_R(1.5) * QA_SQRT(d->L) * qa_spow(e, QA_R(0.5)) + d->z1);
    d->z1 += dt * (-QA_R(1.1) * d->L * qa_sign(e));
    d->z0 = qa_clamp(finite_or(d->z0, f), -QA_BIG, QA_BIG);
    d->z1 = qa_clamp(finite_or(d->z1, 0), -QA_BIG, QA_BIG);
    return d->z1;
}

int qa_pid_check(const qa_pid_params *p)
{
    if (!p) return QA_ERR_NULL;
    if (!qa_isfinite(p->kp) || !qa_isfinite(p->ki) || !qa_isfinite(p->kd) || !qa_isfinite(p->i_limit) ||
        !qa_isfinite(p->out_limit) || !qa_isfinite(p->d_cutoff_hz))
        return QA_ERR_NONFINITE;
    if (p->kp < 0 || p->ki < 0 || p->kd < 0 || p->i_limit < 0 || p->out_limit <= 0) return QA_ERR_PARAM;
    return QA_OK;
}

qa_real qa_pid_step(const qa_pid_params *p, qa_pid_state *s, qa_real setpoint, qa_real meas,
                    qa_real rate_meas, qa_real dt)
{
    qa_real e, d_raw, u;
    setpoint = finite_or(setpoint, 0);
    meas = finite_or(meas, setpoint);
    if (!qa_isfinite(dt) || dt <= 0) dt = QA_R(1e-3);
    if (!s->started) { s->prev_meas = meas; s->d_filt = 0; s->integ = 0; s->started = 1; }
    e = setpoint - meas;
    /* derivative on measurement avoids the setpoint kick */
    d_raw = qa_isfinite(rate_meas) ? -rate_meas : -(meas - s->prev_meas) / dt;
    if (p->d_cutoff_hz > 0) {
        qa_real rc = QA_R(1.0) / (QA_R(2.0) * QA_PI * p->d_cutoff_hz);
        (void)qa_pt1(&s->d_filt, dt / (rc + dt), d_raw);
    } else {
        s->d_filt = d_raw;
    }
    s->prev_meas = meas;
    s->integ = qa_clamp(finite_or(s->integ + p->ki * e * dt, 0), -p->i_limit, p->i_limit);
    u = p->kp * e + s->integ + p->kd * s->d_filt;
    return qa_clamp(finite_or(u, 0), -p->out_limit, p->out_limit);
}

int qa_pid_att_check(const qa_pid_att_params *p)
{
    if (!p) return QA_ERR_NULL;
    if (!qa_isfinite(p->kp_angle) || !qa_isfinite(p->rate_max)) return QA_ERR_NONFINITE;
    if (p->kp_angle <= 0 || p->rate_max <= 0) return QA_ERR_PARAM;
    return qa_pid_check(&p->rate);
}

qa_real qa_pid_attitude(const qa_pid_att_params *p, qa_pid_state *s, qa_real angle_err,
                        qa_real rate_meas, qa_real dt)
{
    /* outer P on the angle error gives a rate setpoint; inner rate PID gives τ */
    qa_real rate_sp = qa_clamp(-p->kp_angle * finite_or(angle_err, 0), -p->rate_max, p->rate_max);
    /* D on the rate measurement's own derivative (differenced): no measured d(rate)/dt here */
    return qa_pid_step(&p->rate, s, rate_sp, finite_or(rate_meas, 0), (qa_real)NAN, dt);
}
