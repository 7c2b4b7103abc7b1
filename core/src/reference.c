/* Reference primitives and sequences (EQUATIONS.md §7, §8). */
#include "quadadrc/reference.h"

int qa_reference_check(const qa_reference *r)
{
    int i;
    if (!r) return QA_ERR_NULL;
    if (r->count < 1 || r->count > QA_REF_MAX_SEGMENTS) return QA_ERR_PARAM;
    for (i = 0; i < r->count; i++) {
        const qa_ref_segment *s = &r->seg[i];
        if (s->kind < QA_REF_HOLD || s->kind > QA_REF_POLY) return QA_ERR_METHOD;
        if (!qa_all_finite(s->p0, 3) || !qa_all_finite(s->p1, 3) || !qa_all_finite(s->amp, 3) ||
            !qa_all_finite(s->freq, 3) || !qa_all_finite(s->phase, 3) || !qa_all_finite(s->offset, 3) ||
            !qa_isfinite(s->t_begin) || !qa_isfinite(s->radius) || !qa_isfinite(s->omega) ||
            !qa_isfinite(s->phase0) || !qa_isfinite(s->duration) || !qa_isfinite(s->yaw0) ||
            !qa_isfinite(s->yaw_rate) || !qa_isfinite(s->yaw_amp) || !qa_isfinite(s->yaw_freq) ||
            !qa_isfinite(s->yaw_phase))
            return QA_ERR_NONFINITE;
        if (s->kind == QA_REF_POLY && s->duration <= 0) return QA_ERR_PARAM;
        if (s->kind == QA_REF_CIRCLE && s->radius < 0) return QA_ERR_PARAM;
        if (i > 0 && s->t_begin < r->seg[i - 1].t_begin) return QA_ERR_PARAM;
    }
    return QA_OK;
}

void qa_smooth_step(qa_real s, qa_real d[5])
{
    /* β = Σ c_k s^k, k = 5..10 (§8); all derivatives up to 4 vanish at s = 0 and 1 */
    static const qa_real c[11] = {0, 0, 0, 0, 0, QA_R(252.0), QA_R(-1050.0), QA_R(1800.0),
                                  QA_R(-1575.0), QA_R(700.0), QA_R(-126.0)};
    int k, j;
    if (!(s > 0)) { d[0] = 0; for (k = 1; k < 5; k++) d[k] = 0; return; }
    if (s >= 1) { d[0] = QA_R(1.0); for (k = 1; k < 5; k++) d[k] = 0; return; }
    for (j = 0; j < 5; j++) {
        qa_real acc = 0;
        for (k = 10; k >= 5; k--) {
            /* coefficient of s^(k−j) in the j-th derivative: c_k k!/(k−j)! */
            qa_real f = c[k];
            int m;
            for (m = 0; m < j; m++) f *= (qa_real)(k - m);
            acc = acc * s + f;
        }
        /* Horner above evaluates Σ f_k s^(k−5); restore the power s^(5−j) */
        for (k = 0; k < 5 - j; k++) acc *= s;
        d[j] = acc;
    }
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
    case QA_REF_CIRCLE: {
        qa_real w = g->omega, r = g->radius, ang = w * tau + g->phase0;
        qa_real cs = QA_COS(ang), sn = QA_SIN(ang);
        o->pos[0] = g->p0[0] + r * cs;      o->pos[1] = g->p0[1] + r * sn;
        o->vel[0] = -r * w * sn;            o->vel[1] = r * w * cs;
        o->acc[0] = -r * w * w * cs;        o->acc[1] = -r * w * w * sn;
        o->jerk[0] = r * w * w * w * sn;    o->jerk[1] = -r * w * w * w * cs;
        o->snap[0] = r * w * w * w * w * cs; o->snap[1] = r * w * w * w * w * sn;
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
