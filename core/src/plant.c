/* Paper plant, eqs. (1)–(4), disturbance primitives (§7) and fixed-step integrators. */
#include "quadadrc/plant.h"

int qa_paper_plant_check(const qa_paper_plant *p)
{
    int c, i;
    if (!p) return QA_ERR_NULL;
    if (!qa_isfinite(p->mass_kg) || !qa_isfinite(p->ixx) || !qa_isfinite(p->iyy) ||
        !qa_isfinite(p->izz) || !qa_isfinite(p->g))
        return QA_ERR_NONFINITE;
    if (p->mass_kg <= 0 || p->ixx <= 0 || p->iyy <= 0 || p->izz <= 0 || p->g < 0) return QA_ERR_PARAM;
    for (c = 0; c < QA_CH_N; c++) {
        const qa_disturbance *d = &p->dist[c];
        if (!qa_isfinite(d->constant) || !qa_isfinite(d->slope) || !qa_isfinite(d->drag))
            return QA_ERR_NONFINITE;
        for (i = 0; i < QA_DIST_SINES; i++)
            if (!qa_isfinite(d->amp[i]) || !qa_isfinite(d->freq[i]) || !qa_isfinite(d->phase[i]))
                return QA_ERR_NONFINITE;
    }
    return QA_OK;
}

qa_real qa_disturbance_eval(const qa_disturbance *d, qa_real t, qa_real rate)
{
    qa_real v = d->constant + d->slope * t - d->drag * rate;
    int i;
    for (i = 0; i < QA_DIST_SINES; i++)
        if (d->amp[i] != 0) v += d->amp[i] * QA_SIN(d->freq[i] * t + d->phase[i]);
    return v;
}

void qa_paper_plant_xi(const qa_paper_plant *p, qa_real t, const qa_real s[QA_STATE_N],
                       qa_real xi[QA_CH_N])
{
    /* qa_disturbance_eval per channel, with each distinct sine (ω, phase) evaluated once:
     * the §7 defaults share sin t across four channels */
    qa_real w_seen[QA_CH_N * QA_DIST_SINES], ph_seen[QA_CH_N * QA_DIST_SINES], v_seen[QA_CH_N * QA_DIST_SINES];
    int c, i, j, n_seen = 0;
    for (c = 0; c < QA_CH_N; c++) {
        const qa_disturbance *d = &p->dist[c];
        qa_real v = d->constant + d->slope * t - d->drag * s[QA_S_VX + c];
        for (i = 0; i < QA_DIST_SINES; i++) {
            qa_real sn;
            if (d->amp[i] == 0) continue;
            for (j = 0; j < n_seen; j++)
                if (w_seen[j] == d->freq[i] && ph_seen[j] == d->phase[i]) break;
            if (j == n_seen) {
                w_seen[j] = d->freq[i]; ph_seen[j] = d->phase[i];
                v_seen[j] = QA_SIN(d->freq[i] * t + d->phase[i]);
                n_seen++;
            }
            sn = v_seen[j];
            v += d->amp[i] * sn;
        }
        xi[c] = v;
    }
    xi[QA_CH_Z] -= p->g;
    if (p->gyroscopic) {
        qa_real dpsi = s[QA_S_DPSI], dth = s[QA_S_DTHETA], dphi = s[QA_S_DPHI];
        /* §1: gyroscopic part of ξη */
        xi[QA_CH_PSI] += dth * dphi * (p->ixx - p->iyy) / p->izz;
        xi[QA_CH_THETA] += dphi * dpsi * (p->izz - p->ixx) / p->iyy;
        xi[QA_CH_PHI] += dth * dpsi * (p->iyy - p->izz) / p->ixx;
    }
}

void qa_paper_plant_deriv(const qa_paper_plant *p, qa_real t, const qa_real s[QA_STATE_N],
                          qa_real thrust_n, const qa_real tau[3], qa_real ds[QA_STATE_N])
{
    qa_real xi[QA_CH_N];
    qa_real cps = QA_COS(s[QA_S_PSI]), sps = QA_SIN(s[QA_S_PSI]);
    qa_real cth = QA_COS(s[QA_S_THETA]), sth = QA_SIN(s[QA_S_THETA]);
    qa_real cph = QA_COS(s[QA_S_PHI]), sph = QA_SIN(s[QA_S_PHI]);
    qa_real a = thrust_n / p->mass_kg;
    int i;
    qa_paper_plant_xi(p, t, s, xi);
    for (i = 0; i < 6; i++) ds[i] = s[6 + i];
    ds[QA_S_VX] = a * (cps * sth * cph + sps * sph) + xi[QA_CH_X]; /* (1) */
    ds[QA_S_VY] = a * (sps * sth * cph - cps * sph) + xi[QA_CH_Y]; /* (2) */
    ds[QA_S_VZ] = a * cth * cph + xi[QA_CH_Z];                     /* (3) */
    for (i = 0; i < 3; i++) ds[QA_S_DPSI + i] = tau[i] + xi[QA_CH_PSI + i]; /* (4) */
}

void qa_paper_plant_step(const qa_paper_plant *p, qa_real t, qa_real s[QA_STATE_N],
                         qa_real thrust_n, const qa_real tau[3], qa_real dt, int integrator)
{
    qa_real k1[QA_STATE_N], k2[QA_STATE_N], k3[QA_STATE_N], k4[QA_STATE_N], tmp[QA_STATE_N];
    int i;
    qa_paper_plant_deriv(p, t, s, thrust_n, tau, k1);
    if (integrator != QA_INT_RK4) {
        for (i = 0; i < QA_STATE_N; i++) s[i] += dt * k1[i];
        return;
    }
    for (i = 0; i < QA_STATE_N; i++) tmp[i] = s[i] + QA_R(0.5) * dt * k1[i];
    qa_paper_plant_deriv(p, t + QA_R(0.5) * dt, tmp, thrust_n, tau, k2);
    for (i = 0; i < QA_STATE_N; i++) tmp[i] = s[i] + QA_R(0.5) * dt * k2[i];
    qa_paper_plant_deriv(p, t + QA_R(0.5) * dt, tmp, thrust_n, tau, k3);
    for (i = 0; i < QA_STATE_N; i++) tmp[i] = s[i] + dt * k3[i];
    qa_paper_plant_deriv(p, t + dt, tmp, thrust_n, tau, k4);
    for (i = 0; i < QA_STATE_N; i++)
        s[i] += dt / QA_R(6.0) * (k1[i] + QA_R(2.0) * k2[i] + QA_R(2.0) * k3[i] + k4[i]);
}
