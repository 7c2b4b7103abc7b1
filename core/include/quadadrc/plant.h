/* The paper's quadrotor model, eqs. (1)–(4), with the gyroscopic terms and disturbance
 * primitives of EQUATIONS.md §1 and §7, and fixed-step Euler / RK4 integrators. */
#ifndef QUADADRC_PLANT_H
#define QUADADRC_PLANT_H
#include "quadadrc/qa_types.h"

/* State layout: q = (x, y, z), η = (ψ, θ, φ), then their rates. */
enum {
    QA_S_X = 0, QA_S_Y, QA_S_Z, QA_S_PSI, QA_S_THETA, QA_S_PHI,
    QA_S_VX, QA_S_VY, QA_S_VZ, QA_S_DPSI, QA_S_DTHETA, QA_S_DPHI,
    QA_STATE_N
};
/* Disturbance channels, same order as the configuration coordinates. */
enum { QA_CH_X = 0, QA_CH_Y, QA_CH_Z, QA_CH_PSI, QA_CH_THETA, QA_CH_PHI, QA_CH_N };

typedef enum { QA_INT_EULER = 0, QA_INT_RK4 = 1 } qa_integrator;

#define QA_DIST_SINES 2
/* d(t, v) = constant + Σ_i amp_i sin(freq_i t + phase_i) − drag · v + slope · t
 * (v = the rate of the channel's own coordinate), in acceleration units. */
typedef struct {
    qa_real constant;
    qa_real slope;
    qa_real drag;
    qa_real amp[QA_DIST_SINES];
    qa_real freq[QA_DIST_SINES];   /* rad/s */
    qa_real phase[QA_DIST_SINES];  /* rad */
} qa_disturbance;

typedef struct {
    qa_real mass_kg;
    qa_real ixx, iyy, izz;         /* kg·m², used by the gyroscopic terms */
    qa_real g;                     /* m/s²; the z disturbance ξz = −g + d_z */
    int gyroscopic;                /* 1: add the §1 gyroscopic terms to ξη */
    qa_disturbance dist[QA_CH_N];
} qa_paper_plant;

int qa_paper_plant_check(const qa_paper_plant *p);
qa_real qa_disturbance_eval(const qa_disturbance *d, qa_real t, qa_real rate);
/* Total lumped disturbances ξ (x, y, z, ψ, θ, φ) at (t, s): ξz includes −g. */
void qa_paper_plant_xi(const qa_paper_plant *p, qa_real t, const qa_real s[QA_STATE_N],
                       qa_real xi[QA_CH_N]);
/* ṡ = f(t, s, F, τ) per eqs. (1)–(4); tau = (τψ, τθ, τφ). */
void qa_paper_plant_deriv(const qa_paper_plant *p, qa_real t, const qa_real s[QA_STATE_N],
                          qa_real thrust_n, const qa_real tau[3], qa_real ds[QA_STATE_N]);
/* One fixed step of length dt with (F, τ) held (zero-order hold). */
void qa_paper_plant_step(const qa_paper_plant *p, qa_real t, qa_real s[QA_STATE_N],
                         qa_real thrust_n, const qa_real tau[3], qa_real dt, int integrator);

#endif
