/* Wind for the flight experiment in silico (EQUATIONS.md §8): a fan at a fixed point
 * blowing along an axis (+x by default), plus a uniform wind and optional turbulence.
 * The field is an air VELOCITY (world frame, m/s); the force on the drone is the rigid
 * body's own drag on the relative air velocity (rigid_body.h: quadratic drag
 * coefficient ½ρC_dA = 0.006 N/(m/s)² for ρ = 1.2 kg/m³, C_dA = 0.01 m²), so there is
 * one implementation of the force: qa_wind_force_on_body() only rotates it to world.
 *
 * Fan model, at a point p: d = (p − fan_pos)·axis (distance along the axis), ρ = the
 * distance from the axis.
 * - Axial speed V(d) from a table (distance, speed), linearly interpolated; for
 *   0 < d < first distance it holds the first speed (the jet core next to the fan);
 *   d <= 0 (behind the fan's plane) gives 0; beyond the last distance either 0
 *   (QA_WIND_BEYOND_ZERO, a step) or a linear taper to 0 over taper_m
 *   (QA_WIND_BEYOND_TAPER, continuous; the default).
 * - A widening cone: radius r(d) = cone_radius_m + cone_spread (d − cone_ref_dist_m),
 *   floored at 1 cm; the speed is V(d) inside, 0 outside, with a smooth edge of width
 *   w = cone_edge · r(d) centred on r(d): profile 1 − S((ρ − r + w/2)/w), S the cubic
 *   smoothstep 3s² − 2s³, so the speed (and the drag force) is continuous (C1) across
 *   the edge.
 * - Direction: along the axis (no swirl, no entrainment inflow).
 * Turbulence: n(t) a unit-variance first-order Gauss–Markov process per axis (time
 * constant turb_tau_s, exact discretisation n ← a n + √(1 − a²) N(0, 1), a = e^(−dt/τ)),
 * the same everywhere (the drone is a point); its std per axis is
 * turb_sigma_mps[i] + turb_intensity · |V_fan(p)|: an absolute part plus a part
 * proportional to the local jet speed.
 * Total: air(p, t) = uniform_mps + V_fan(p) axis + std(p) ∘ n(t).
 */
#ifndef QUADADRC_WIND_H
#define QUADADRC_WIND_H
#include "quadadrc/qa_types.h"
#include "quadadrc/rigid_body.h"
#include "quadadrc/sensing.h"

#define QA_WIND_TABLE_MAX 16

typedef enum { QA_WIND_BEYOND_ZERO = 0, QA_WIND_BEYOND_TAPER = 1 } qa_wind_beyond;

typedef struct {
    int fan_enabled;                       /* 0: no fan (uniform wind and turbulence only) */
    qa_real fan_pos_m[3];                  /* §8 default: x = −3 m, on the y = 0 axis, z = 1 m */
    qa_real fan_axis[3];                   /* blowing direction, normalised by init; (1, 0, 0) */
    int table_len;                         /* 1..QA_WIND_TABLE_MAX */
    qa_real table_dist_m[QA_WIND_TABLE_MAX];   /* strictly increasing, > 0 */
    qa_real table_speed_mps[QA_WIND_TABLE_MAX];/* >= 0 */
    int beyond;                            /* qa_wind_beyond */
    qa_real taper_m;                       /* taper length for QA_WIND_BEYOND_TAPER, > 0 */
    qa_real cone_radius_m;                 /* r at cone_ref_dist_m */
    qa_real cone_ref_dist_m;
    qa_real cone_spread;                   /* dr/dd (m per m) */
    qa_real cone_edge;                     /* edge width / r, in (0, 2] */
    qa_real uniform_mps[3];                /* constant wind everywhere */
    qa_real turb_sigma_mps[3];             /* absolute turbulence std per axis */
    qa_real turb_intensity;                /* extra std per unit of local fan speed */
    qa_real turb_tau_s;                    /* correlation time, > 0 */
    int seed;
} qa_wind_params;

typedef struct {
    qa_wind_params p;
    qa_rng rng;
    qa_real turb[3];                       /* unit-variance Gauss–Markov state */
} qa_wind;

/* EQUATIONS.md §8 defaults: fan at (−3, 0, 1) m blowing +x, table 4.5, 3.4, 2.5, 1.7,
 * 1.0 m/s at 1..5 m, taper to 0 over 1 m beyond 5 m, cone 0.5 m radius at 1 m
 * widening 0.25 m per m (a 0.5 m fan at d = 0; a guess), edge 40 % of r; no uniform
 * wind, no turbulence (turb_tau_s 0.5 s when switched on); fan_enabled = 1, seed 3. */
void qa_wind_params_default(qa_wind_params *p);
int qa_wind_check(const qa_wind_params *p);
/* Copy, normalise the axis, seed the turbulence (state drawn from its stationary law). */
int qa_wind_init(qa_wind *w, const qa_wind_params *p);
/* Mean fan speed (m/s, along the axis) at pos: table × cone profile (0 without fan). */
qa_real qa_wind_fan_speed(const qa_wind *w, const qa_real pos_m[3]);
/* Air velocity (world, m/s) at pos now: uniform + fan + turbulence. */
void qa_wind_eval(const qa_wind *w, const qa_real pos_m[3], qa_real air_mps[3]);
/* Advance the turbulence by dt (no-op without turbulence). */
void qa_wind_advance(qa_wind *w, qa_real dt);
/* Aerodynamic drag force (world, N) of the rigid body in state s in the air velocity
 * air_mps: the rigid body's own drag (qa_rigid_outputs_eval), rotated to world. */
int qa_wind_force_on_body(const qa_rigid_params *body, const qa_rigid_state *s,
                          const qa_real air_mps[3], qa_real force_world_n[3]);

#endif
