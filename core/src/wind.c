/* Fan wind field, uniform wind and Gauss–Markov turbulence (model in wind.h). */
#include "quadadrc/wind.h"

void qa_wind_params_default(qa_wind_params *p)
{
    static const qa_real dist[5] = { QA_R(1.0), QA_R(2.0), QA_R(3.0), QA_R(4.0), QA_R(5.0) };
    static const qa_real speed[5] = { QA_R(4.5), QA_R(3.4), QA_R(2.5), QA_R(1.7), QA_R(1.0) };
    int i;
    if (!p) return;
    p->fan_enabled = 1;
    p->fan_pos_m[0] = QA_R(-3.0); p->fan_pos_m[1] = QA_R(0.0); p->fan_pos_m[2] = QA_R(1.0);
    p->fan_axis[0] = QA_R(1.0); p->fan_axis[1] = QA_R(0.0); p->fan_axis[2] = QA_R(0.0);
    p->table_len = 5;
    for (i = 0; i < QA_WIND_TABLE_MAX; i++) {
        p->table_dist_m[i] = i < 5 ? dist[i] : QA_R(0.0);
        p->table_speed_mps[i] = i < 5 ? speed[i] : QA_R(0.0);
    }
    p->beyond = QA_WIND_BEYOND_TAPER;
    p->taper_m = QA_R(1.0);
    p->cone_radius_m = QA_R(0.5);
    p->cone_ref_dist_m = QA_R(1.0);
    p->cone_spread = QA_R(0.25);
    p->cone_edge = QA_R(0.4);
    for (i = 0; i < 3; i++) { p->uniform_mps[i] = QA_R(0.0); p->turb_sigma_mps[i] = QA_R(0.0); }
    p->turb_intensity = QA_R(0.0);
    p->turb_tau_s = QA_R(0.5);
    p->seed = 3;
}

int qa_wind_check(const qa_wind_params *p)
{
    int i;
    qa_real n2 = 0;
    if (!p) return QA_ERR_NULL;
    for (i = 0; i < 3; i++) {
        if (!qa_isfinite(p->fan_pos_m[i]) || !qa_isfinite(p->fan_axis[i]) || !qa_isfinite(p->uniform_mps[i]) ||
            !qa_isfinite(p->turb_sigma_mps[i]))
            return QA_ERR_NONFINITE;
        if (p->turb_sigma_mps[i] < 0) return QA_ERR_PARAM;
        n2 += p->fan_axis[i] * p->fan_axis[i];
    }
    if (!qa_isfinite(p->taper_m) || !qa_isfinite(p->cone_radius_m) || !qa_isfinite(p->cone_ref_dist_m) ||
        !qa_isfinite(p->cone_spread) || !qa_isfinite(p->cone_edge) || !qa_isfinite(p->turb_intensity) ||
        !qa_isfinite(p->turb_tau_s))
        return QA_ERR_NONFINITE;
    if (p->turb_intensity < 0 || !(p->turb_tau_s > 0)) return QA_ERR_PARAM;
    if (!p->fan_enabled) return QA_OK;
    if (!(n2 > QA_R(1e-12))) return QA_ERR_PARAM;
    if (p->table_len < 1 || p->table_len > QA_WIND_TABLE_MAX) return QA_ERR_PARAM;
    for (i = 0; i < p->table_len; i++) {
        if (!qa_isfinite(p->table_dist_m[i]) || !qa_isfinite(p->table_speed_mps[i])) return QA_ERR_NONFINITE;
        if (!(p->table_dist_m[i] > 0) || p->table_speed_mps[i] < 0) return QA_ERR_PARAM;
        if (i > 0 && !(p->table_dist_m[i] > p->table_dist_m[i - 1])) return QA_ERR_PARAM;
    }
    if (p->beyond != QA_WIND_BEYOND_ZERO && p->beyond != QA_WIND_BEYOND_TAPER) return QA_ERR_METHOD;
    if (p->beyond == QA_WIND_BEYOND_TAPER && !(p->taper_m > 0)) return QA_ERR_PARAM;
    if (!(p->cone_radius_m > 0) || p->cone_ref_dist_m < 0 || p->cone_spread < 0) return QA_ERR_PARAM;
    if (!(p->cone_edge > 0) || p->cone_edge > QA_R(2.0)) return QA_ERR_PARAM;
    return QA_OK;
}

int qa_wind_init(qa_wind *w, const qa_wind_params *p)
{
    int st, i;
    qa_real n;
    if (!w) return QA_ERR_NULL;
    if ((st = qa_wind_check(p)) != QA_OK) return st;
    w->p = *p;
    n = QA_SQRT(p->fan_axis[0] * p->fan_axis[0] + p->fan_axis[1] * p->fan_axis[1] +
                p->fan_axis[2] * p->fan_axis[2]);
    if (n > 0)
        for (i = 0; i < 3; i++) w->p.fan_axis[i] = p->fan_axis[i] / n;
    qa_rng_seed(&w->rng, (uint64_t)(unsigned)p->seed ^ 0x77696E6400000000ULL);
    for (i = 0; i < 3; i++) w->turb[i] = qa_rng_gauss(&w->rng); /* stationary start */
    return QA_OK;
}

/* table speed at axial distance d */
static qa_real table_speed(const qa_wind_params *p, qa_real d)
{
    int n = p->table_len;
    qa_real d_last;
    if (!(d > 0)) return QA_R(0.0);
    if (d <= p->table_dist_m[0]) return p->table_speed_mps[0];
    d_last = p->table_dist_m[n - 1];
    if (d >= d_last) {
        if (p->beyond == QA_WIND_BEYOND_TAPER && d < d_last + p->taper_m)
            return p->table_speed_mps[n - 1] * (QA_R(1.0) - (d - d_last) / p->taper_m);
        return (d == d_last) ? p->table_speed_mps[n - 1] : QA_R(0.0);
    }
    return qa_interp_table(p->table_dist_m, p->table_speed_mps, n, d);
}

qa_real qa_wind_fan_speed(const qa_wind *w, const qa_real pos_m[3])
{
    const qa_wind_params *p;
    qa_real rel[3], d, rho2, rho, r, h, s, prof;
    int i;
    if (!w || !pos_m) return QA_R(0.0);
    p = &w->p;
    if (!p->fan_enabled) return QA_R(0.0);
    for (i = 0; i < 3; i++) rel[i] = pos_m[i] - p->fan_pos_m[i];
    d = rel[0] * p->fan_axis[0] + rel[1] * p->fan_axis[1] + rel[2] * p->fan_axis[2];
    if (!(d > 0)) return QA_R(0.0);
    rho2 = rel[0] * rel[0] + rel[1] * rel[1] + rel[2] * rel[2] - d * d;
    rho = rho2 > 0 ? QA_SQRT(rho2) : QA_R(0.0);
    r = p->cone_radius_m + p->cone_spread * (d - p->cone_ref_dist_m);
    if (r < QA_R(0.01)) r = QA_R(0.01);
    h = p->cone_edge * r;
    s = (rho - (r - QA_R(0.5) * h)) / h;
    if (s <= 0) prof = QA_R(1.0);
    else if (s >= 1) return QA_R(0.0);
    else prof = QA_R(1.0) - s * s * (QA_R(3.0) - QA_R(2.0) * s);
    return prof * table_speed(p, d);
}

void qa_wind_eval(const qa_wind *w, const qa_real pos_m[3], qa_real air_mps[3])
{
    const qa_wind_params *p;
    qa_real v;
    int i;
    if (!air_mps) return;
    if (!w || !pos_m) { air_mps[0] = air_mps[1] = air_mps[2] = QA_R(0.0); return; }
    p = &w->p;
    v = qa_wind_fan_speed(w, pos_m);
    for (i = 0; i < 3; i++) {
        qa_real sd = p->turb_sigma_mps[i] + p->turb_intensity * QA_FABS(v);
        air_mps[i] = p->uniform_mps[i] + v * p->fan_axis[i] + sd * w->turb[i];
    }
}

void qa_wind_advance(qa_wind *w, qa_real dt)
{
    qa_real a, b;
    int i;
    if (!w || !(dt > 0)) return;
    if (w->p.turb_intensity == 0 && w->p.turb_sigma_mps[0] == 0 && w->p.turb_sigma_mps[1] == 0 &&
        w->p.turb_sigma_mps[2] == 0)
        return;
    a = QA_EXP(-dt / w->p.turb_tau_s);
    b = QA_SQRT(QA_R(1.0) - a * a);
    for (i = 0; i < 3; i++) w->turb[i] = a * w->turb[i] + b * qa_rng_gauss(&w->rng);
}

int qa_wind_force_on_body(const qa_rigid_params *body, const qa_rigid_state *s,
                          const qa_real air_mps[3], qa_real force_world_n[3])
{
    qa_rigid_outputs o;
    qa_real R[9];
    int st, i;
    if (!body || !s || !force_world_n) return QA_ERR_NULL;
    force_world_n[0] = force_world_n[1] = force_world_n[2] = QA_R(0.0);
    if ((st = qa_rigid_outputs_eval(body, s, air_mps, &o)) != QA_OK) return st;
    if ((st = qa_quat_to_rotm(s->quat, R)) != QA_OK) return st;
    for (i = 0; i < 3; i++)
        force_world_n[i] = R[3 * i] * o.drag_force_body_n[0] + R[3 * i + 1] * o.drag_force_body_n[1] +
                           R[3 * i + 2] * o.drag_force_body_n[2];
    return QA_OK;
}
