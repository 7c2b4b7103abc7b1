/* Closed-loop stepper for the paper's hierarchical loop (EQUATIONS.md §2–§5): the outer
 * position law (ADRC, CT or PID) gives F and the angle references θ*, φ*; the attitude
 * law (ADRC, CT or PID) gives τ; the paper plant integrates at dt with the controls held
 * over the controller period Ts (zero-order hold). One call runs a whole scenario and
 * writes every signal into a caller-provided buffer; no heap, no globals, no I/O. */
#ifndef QUADADRC_SIM_H
#define QUADADRC_SIM_H
#include "quadadrc/qa_types.h"
#include "quadadrc/gpio.h"
#include "quadadrc/control.h"
#include "quadadrc/plant.h"
#include "quadadrc/reference.h"
#include "quadadrc/outer_loop.h"

typedef enum { QA_OUTER_ADRC = 0, QA_OUTER_CT = 1, QA_OUTER_PID = 2 } qa_outer_law;
typedef enum { QA_ATT_ADRC = 0, QA_ATT_CT = 1, QA_ATT_PID = 2 } qa_attitude_law;
typedef enum { QA_RATE_TRUE = 0, QA_RATE_RED = 1 } qa_rate_source; /* CT's σ̇ */

/* Logged signals, one column each (units in the names the binding gives them). */
typedef enum {
    QA_SIG_T = 0,
    QA_SIG_X, QA_SIG_Y, QA_SIG_Z, QA_SIG_PSI, QA_SIG_THETA, QA_SIG_PHI,
    QA_SIG_VX, QA_SIG_VY, QA_SIG_VZ, QA_SIG_DPSI, QA_SIG_DTHETA, QA_SIG_DPHI,
    QA_SIG_X_REF, QA_SIG_Y_REF, QA_SIG_Z_REF,
    QA_SIG_VX_REF, QA_SIG_VY_REF, QA_SIG_VZ_REF,
    QA_SIG_AX_REF, QA_SIG_AY_REF, QA_SIG_AZ_REF,
    QA_SIG_PSI_REF, QA_SIG_THETA_REF, QA_SIG_PHI_REF,
    QA_SIG_THRUST, QA_SIG_TAU_PSI, QA_SIG_TAU_THETA, QA_SIG_TAU_PHI,
    QA_SIG_UX, QA_SIG_UY, QA_SIG_UZ,
    QA_SIG_X_HAT, QA_SIG_Y_HAT, QA_SIG_Z_HAT,
    QA_SIG_VX_HAT, QA_SIG_VY_HAT, QA_SIG_VZ_HAT,
    QA_SIG_XI_X_HAT, QA_SIG_XI_Y_HAT, QA_SIG_XI_Z_HAT,
    QA_SIG_EPSI_HAT, QA_SIG_ETHETA_HAT, QA_SIG_EPHI_HAT,
    QA_SIG_DEPSI_HAT, QA_SIG_DETHETA_HAT, QA_SIG_DEPHI_HAT,
    QA_SIG_XI_PSI_HAT, QA_SIG_XI_THETA_HAT, QA_SIG_XI_PHI_HAT,
    QA_SIG_XI_X, QA_SIG_XI_Y, QA_SIG_XI_Z, QA_SIG_XI_PSI, QA_SIG_XI_THETA, QA_SIG_XI_PHI,
    QA_SIG_SAT_THRUST, QA_SIG_SAT_ANGLE,
    QA_SIG_COUNT
} qa_signal;

/* Name of a signal column with its unit, e.g. "thrust_n"; NULL when out of range. */
const char *qa_signal_name(int sig);

typedef struct {
    /* plant and scenario */
    qa_paper_plant plant;
    qa_reference reference;
    qa_real x0[QA_STATE_N];
    qa_real dt_s;                  /* plant step */
    qa_real duration_s;            /* an integer multiple of outer_loop.period_s */
    int integrator;                /* qa_integrator for the plant */
    qa_real transient_s;           /* summary statistics use t >= transient_s */
    int log_every;                 /* log one controller sample in log_every (>= 1) */
    /* law selection */
    int outer;                     /* qa_outer_law */
    int attitude;                  /* qa_attitude_law */
    /* The outer loop: its period is the controller period Ts of every law (an integer
     * multiple of dt_s); its z / xy saturations and guards are shared by every outer law (so
     * comparisons are fair); its observers, gains and options are the ADRC position loop's.
     * outer_loop.observer_method also discretizes the attitude observers; k_psi and
     * yaw_rate_max are unused (the paper model takes τψ from the attitude law). */
    qa_outer_params outer_loop;
    /* ADRC attitude */
    qa_observer_gains obs_att[3];  /* ψ, θ, φ error observers */
    qa_adrc_att_params att[3];     /* ψ, θ, φ */
    int observer_init_from_state;  /* 1: start observers at the measured position, −g in z */
    /* continuous twisting */
    qa_ct_params ct_pos[3];
    qa_ct_params ct_att[3];
    int ct_rate_source;            /* qa_rate_source */
    qa_real red_L_pos, red_L_att;  /* RED Lipschitz constants */
    /* PID */
    qa_pid_params pid_pos[3];      /* x, y, z: output is an acceleration (m/s²) */
    qa_pid_att_params pid_att[3];  /* ψ, θ, φ */
} qa_sim_config;

typedef struct {
    int status;                    /* QA_OK, or the configuration error */
    int samples;                   /* logged rows written */
    int steps;                     /* controller steps executed */
    int diverged;                  /* 1 if the state became non-finite or |·| > 1e6 */
    qa_real diverged_at_s;
    qa_real position_error_rms_m;  /* over t >= transient_s: sqrt(mean ‖q − q*‖²) */
    qa_real max_position_error_m;
    qa_real orientation_error_rms_rad;
    qa_real thrust_rms_n;
    qa_real torque_rms;            /* sqrt(mean ‖τ‖²), rad/s² */
    int thrust_saturated_steps;
    int angle_saturated_steps;
    int torque_saturated_steps;    /* controller steps with some |τ_i| at its law's limit */
} qa_sim_summary;

/* Validate a configuration: QA_OK or the first error found. */
int qa_sim_check(const qa_sim_config *c);
/* Number of logged rows a run produces (capacity to allocate per signal). */
int qa_sim_rows(const qa_sim_config *c);
/* Run one scenario. out, when not NULL, is a [QA_SIG_COUNT][capacity] buffer (signal-major)
 * receiving qa_sim_rows() rows per signal; summary must not be NULL. */
int qa_sim_run(const qa_sim_config *c, qa_real *out, int capacity, qa_sim_summary *summary);
/* Run n scenarios; out (optional) holds n consecutive [QA_SIG_COUNT][capacity] blocks. */
int qa_sim_run_batch(const qa_sim_config *c, int n, qa_real *out, int capacity,
                     qa_sim_summary *summaries);

/* The data-parallel batch (sim_batch.c, host builds only; the embedded build has the scalar
 * path above): the summaries qa_sim_run_batch gives without a log, for vehicles run
 * QA_SIM_BLOCK at a time in structure-of-arrays form (16 lanes: two AVX-512 or four AVX2
 * vectors per operation). Vehicles that qa_sim_simd_eligible rejects (not ADRC + attitude
 * ADRC, not Euler, observers of order r != 1, outer-loop options other than the paper's, or
 * an invalid configuration) run through qa_sim_run; each summary equals qa_sim_run's to
 * round-off (the polynomial sin, cos and atan below differ from libm by about one unit in
 * the last place). */
#define QA_SIM_BLOCK 16
int qa_sim_simd_eligible(const qa_sim_config *c);
int qa_sim_run_batch_simd(const qa_sim_config *c, int n, qa_sim_summary *summaries);
/* The block's kernels, exposed for their tests: sin and cos, and atan, of QA_SIM_BLOCK values. */
void qa_sim_vsincos(const qa_real x[QA_SIM_BLOCK], qa_real sn[QA_SIM_BLOCK], qa_real cs[QA_SIM_BLOCK]);
void qa_sim_vatan(const qa_real x[QA_SIM_BLOCK], qa_real y[QA_SIM_BLOCK]);

#endif
