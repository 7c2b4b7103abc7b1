/* Reference primitives and sequences (EQUATIONS.md §7, §8). */
#include "quadadrc/reference.h"

int qa_reference_check(const qa_reference *r)
{
    int i;
    if (!r) return QA_ERR_NULL;
    if (r->count < 1 || r->count > QA_REF_MAX_SEGMENTS) return QA_ERR_PARAM;
    for (i = 0; i < r->count; i++) {
        const qa_ref_segment *s = &r->seg[i];
        if (s->kind < QA_REF_HOLD || s->kind > QA_REF_SPIRAL) return QA_ERR_METHOD;
        if (!qa_all_finite(s->p0, 3) || !qa_all_finite(s->p1, 3) || !qa_all_finite(s->amp, 3) ||
            !qa_all_finite(s->freq, 3) || !qa_all_finite(s->phase, 3) || !qa_all_finite(s->offset, 3) ||
            !qa_isfinite(s->t_begin) || !qa_isfinite(s->radius) || !qa_isfinite(s->omega) ||
            !qa_isfinite(s->phase0) || !qa_isfinite(s->radius0) || !qa_isfinite(s->duration) || !qa_isfinite(s->yaw0) ||
            !qa_isfinite(s->yaw_rate) || !qa_isfinite(s->yaw_amp) || !qa_isfinite(s->yaw_freq) ||
            !qa_isfinite(s->yaw_phase))
            return QA_ERR_NONFINITE;
        if ((s->kind == QA_REF_POLY || s->kind == QA_REF_SPIRAL) && !(s->duration > 0)) return QA_ERR_PARAM;
        if ((s->kind == QA_REF_CIRCLE || s->kind == QA_REF_SPIRAL) && s->radius < 0) return QA_ERR_PARAM;
        if (s->kind == QA_REF_SPIRAL && s->radius0 < 0) return QA_ERR_PARAM;
        if (i > 0 && s->t_begin < r->seg[i - 1].t_begin) return QA_ERR_PARAM;
    }
    return QA_OK;
}

void qa_smooth_step(qa_real s, qa_real d[5])
{
    /* β = I_s(5, 6) (§8's polynomial), evaluated without cancellation: its Bernstein form
     * Σ_{j=5}^{10} C(10, j) s^j (1 − s)^(10−j) of positive terms (for s > ½ as 1 minus the
     * terms j < 5, so β <= 1), and the factored derivatives
     * β' = 1260 s⁴(1 − s)⁵, β'' = 1260 s³(1 − s)⁴(4 − 9s),
     * β''' = 5040 s²(1 − s)³(18s² − 16s + 3), β'''' = 15120 s(1 − s)²(−42s³ + 56s² − 21s + 2) */
    static const qa_real binom[11] = {QA_R(1.0), QA_R(10.0), QA_R(45.0), QA_R(120.0), QA_R(210.0), QA_R(252.0),
                                      QA_R(210.0), QA_R(120.0), QA_R(45.0), QA_R(10.0), QA_R(1.0)};
    qa_real o, sp[11], op[11], b = 0;
    int k;
    if (!(s > 0)) { d[0] = 0; for (k = 1; k < 5; k++) d[k] = 0; return; }
    if (s >= 1) { d[0] = QA_R(1.0); for (k = 1; k < 5; k++) d[k] = 0; return; }
    o = QA_R(1.0) - s;
    sp[0] = QA_R(1.0); op[0] = QA_R(1.0);
    for (k = 1; k <= 10; k++) { sp[k] = sp[k - 1] * s; op[k] = op[k - 1] * o; }
    if (s <= QA_R(0.5)) {
        for (k = 5; k <= 10; k++) b += binom[k] * sp[k] * op[10 - k];
    } else {
        for (k = 0; k < 5; k++) b += binom[k] * sp[k] * op[10 - k];
        b = QA_R(1.0) - b;
    }
    d[0] = b;
    d[1] = QA_R(1260.0) * sp[4] * op[5];
    d[2] = QA_R(1260.0) * sp[3] * op[4] * (QA_R(4.0) - QA_R(9.0) * s);
    d[3] = QA_R(5040.0) * sp[2] * op[3] * ((QA_R(18.0) * s - QA_R(16.0)) * s + QA_R(3.0));
    d[4] = QA_R(15120.0) * s * op[2] * (((QA_R(-42.0) * s + QA_R(56.0)) * s - QA_R(21.0)) * s + QA_R(2.0));
}

static void eval_segment(const qa_ref_segment *g, qa_real tau, qa_ref_sample *o)
{
    int i;
    for (i = 0; i < 3; i++) { o->pos[i] = g->p0[i]; o->vel[i] = 0; o->acc[i] = 0; o->jerk[i] = 0; o->snap[i] = 0; }
    switch (g->kind) {
    case QA_REF_LISSAJOUS:
        for (i = 0; i < 3; i++) {
            qa_real w = g->freq[i], a = g->amp[i];
            qa_real sn = QA_SIN(w * tau + g->phase[i]), cs = QA_COS(w * tau + g->phase[i]);
            o->pos[i] = g->offset[i] + a * sn;
            o->vel[i] = a * w * cs;
            o->acc[i] = -a * w * w * sn;
            o->jerk[i] = -a * w * w * w * cs;
            o->snap[i] = a * w * w * w * w * sn;
        }
        break;
    case QA_REF_CIRCLE:
    case QA_REF_SPIRAL: {
        /* p = c + ρ u, u = (cos, sin)(ω τ + φ0), n = u rotated by 90°: u' = ω n, n' = −ω u,
         * so d^k p = Σ_j C(k, j) ρ^(k−j) ω^j R^j u (Leibniz) with R^j u = u, n, −u, −n, u.
         * Circle: ρ = radius; spiral: ρ = radius0 + (radius − radius0) β(τ / duration), §8 β */
        qa_real w = g->omega, w2 = w * w, ang = w * tau + g->phase0;
        qa_real cs = QA_COS(ang), sn = QA_SIN(ang), rho[5], au[5], an[5];
        rho[0] = g->radius; rho[1] = 0; rho[2] = 0; rho[3] = 0; rho[4] = 0;
        if (g->kind == QA_REF_SPIRAL) {
            qa_real d[5], inv = QA_R(1.0) / g->duration, scale = g->radius - g->radius0;
            qa_smooth_step(tau * inv, d);
            rho[0] = g->radius0 + scale * d[0];
            for (i = 1; i < 5; i++) { scale *= inv; rho[i] = scale * d[i]; }
        }
        au[0] = rho[0];                                         an[0] = 0;
        au[1] = rho[1];                                         an[1] = rho[0] * w;
        au[2] = rho[2] - rho[0] * w2;                           an[2] = QA_R(2.0) * rho[1] * w;
        au[3] = rho[3] - QA_R(3.0) * rho[1] * w2;               an[3] = (QA_R(3.0) * rho[2] - rho[0] * w2) * w;
        au[4] = rho[4] - QA_R(6.0) * rho[2] * w2 + rho[0] * w2 * w2;
        an[4] = QA_R(4.0) * (rho[3] - rho[1] * w2) * w;
        o->pos[0] = g->p0[0] + au[0] * cs;  o->pos[1] = g->p0[1] + au[0] * sn;
        o->vel[0] = au[1] * cs - an[1] * sn;  o->vel[1] = au[1] * sn + an[1] * cs;
        o->acc[0] = au[2] * cs - an[2] * sn;  o->acc[1] = au[2] * sn + an[2] * cs;
        o->jerk[0] = au[3] * cs - an[3] * sn; o->jerk[1] = au[3] * sn + an[3] * cs;
        o->snap[0] = au[4] * cs - an[4] * sn; o->snap[1] = au[4] * sn + an[4] * cs;
        break;
    }
    case QA_REF_POLY: {
        qa_real d[5], T = g->duration, inv = QA_R(1.0) / T;
        qa_smooth_step(tau * inv, d);
        for (i = 0; i < 3; i++) {
            qa_real dp = g->p1[i] - g->p0[i];
            o->pos[i] = g->p0[i] + dp * d[0];
            o->vel[i] = dp * d[1] * inv;
            o->acc[i] = dp * d[2] * inv * inv;
            o->jerk[i] = dp * d[3] * inv * inv * inv;
            o->snap[i] = dp * d[4] * inv * inv * inv * inv;
        }
        break;
    }
    default:
        break; /* hold */
    }
    o->yaw = g->yaw0 + g->yaw_rate * tau;
    o->yaw_rate = g->yaw_rate;
    o->yaw_acc = 0;
    if (g->yaw_amp != 0) {
        qa_real a = g->yaw_amp, w = g->yaw_freq, ang = w * tau + g->yaw_phase;
        o->yaw += a * QA_SIN(ang);
        o->yaw_rate += a * w * QA_COS(ang);
        o->yaw_acc = -a * w * w * QA_SIN(ang);
    }
}

void qa_reference_eval(const qa_reference *r, qa_real t, qa_ref_sample *out)
{
    int i = 0, n = r->count;
    if (n < 1) { qa_ref_segment zero = {0}; eval_segment(&zero, 0, out); return; }
    if (n > QA_REF_MAX_SEGMENTS) n = QA_REF_MAX_SEGMENTS;
    if (!qa_isfinite(t)) t = 0;
    while (i + 1 < n && t >= r->seg[i + 1].t_begin) i++;
    eval_segment(&r->seg[i], t - r->seg[i].t_begin, out);
}
