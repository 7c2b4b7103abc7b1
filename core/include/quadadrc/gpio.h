/* Generalized proportional integral observer (GPIO), EQUATIONS.md §2 eqs. (7)–(10).
 *
 * Plant seen by the observer: a chain of two integrators with a known input term u,
 *   x1' = x2,  x2' = u + x3,  x3' = x4, ..., x(2+r)' = 0,
 * measurement y = x1. The observer state is (x1, x2, x3 … x(2+r)): position, velocity and
 * r extended (disturbance) terms; x3 is the lumped disturbance ξ̂.
 * Observer: x̂' = A x̂ + B u + L (y − x̂1), so the injection error obeys
 *   e^(n) + λ(n−1) e^(n−1) + … + λ0 e = ξ^(r),   n = 2 + r.
 * lambda[i] is the coefficient of s^i (the paper's λ0, λ1, λ2 for r = 1).
 */
#ifndef QUADADRC_GPIO_H
#define QUADADRC_GPIO_H
#include "quadadrc/qa_types.h"

#define QA_GPIO_MAX_R 3
#define QA_GPIO_MAX_N 5

typedef enum {
    QA_DISC_EULER = 0, /* forward Euler (the paper's simulation) */
    QA_DISC_RK4 = 1,   /* classical Runge–Kutta 4, inputs held over the step (ode4) */
    QA_DISC_ZOH = 2,   /* exact zero-order hold: matrix exponential of the linear observer */
    QA_DISC_SAMPLED = 3 /* observer designed on the exactly sampled plant (Ackermann), error
                         * poles at exp(s_i dt): unbiased for moving signals, unlike 0–2 whose
                         * held measurement biases ξ̂ in proportion to the velocity */
} qa_discretization;

typedef struct {
    int r;                 /* number of extended states, 1..3 */
    int n;                 /* observer dimension, 2 + r */
    int method;            /* qa_discretization */
    qa_real dt;            /* sample time (s) */
    qa_real lambda[QA_GPIO_MAX_N];                /* error polynomial coefficients, s^0 … s^(n−1) */
    qa_real ad[QA_GPIO_MAX_N * QA_GPIO_MAX_N];    /* x̂[k+1] = ad x̂[k] + bd u[k] + ld y[k] (row-major) */
    qa_real bd[QA_GPIO_MAX_N];
    qa_real ld[QA_GPIO_MAX_N];
    qa_real md[QA_GPIO_MAX_N];                    /* current-estimator gain: x̂[k|k] = x̂ + md (y − x̂1) */
    qa_real x[QA_GPIO_MAX_N];                     /* current estimate */
} qa_gpio;

/* Eq. (10) generalised to order r: (s + p)^r (s² + 2ζωn s + ωn²). p <= 0 selects p = ωn. */
int qa_gpio_gains_hurwitz(int r, qa_real zeta, qa_real wn, qa_real p, qa_real lambda_out[]);
/* One-parameter (bandwidth) tuning: (s + ωo)^(2 + r). */
int qa_gpio_gains_bandwidth(int r, qa_real wo, qa_real lambda_out[]);
/* QA_OK when s^n + lambda[n−1] s^(n−1) + … + lambda[0] is Hurwitz (Routh array). */
int qa_poly_is_hurwitz(int n, const qa_real lambda[]);
/* QA_OK when every root of sum a[i] z^i (degree n) lies inside the unit circle (Schur–Cohn). */
int qa_poly_is_schur(int n, const qa_real a[]);

/* Set gains and discretize once (Euler, RK4 or ZOH); state reset to zero.
 * Errors: QA_ERR_ORDER, QA_ERR_NONFINITE, QA_ERR_NOT_HURWITZ, QA_ERR_DT, QA_ERR_METHOD,
 * QA_ERR_UNSTABLE (the discrete error dynamics are not stable at this dt). */
int qa_gpio_init(qa_gpio *o, int r, const qa_real lambda[], qa_real dt, int method);
/* Set the state estimate (n values). */
void qa_gpio_set_state(qa_gpio *o, const qa_real x[]);
/* One sample: y the measured position, u the applied input term (e.g. (cθcφ/m)F).
 * Non-finite y skips the correction (prediction only); non-finite u counts as 0. */
void qa_gpio_step(qa_gpio *o, qa_real y, qa_real u);
/* The current (filtered) estimate x̂[k|k] = x̂[k|k−1] + md (y[k] − x̂1[k|k−1]) given the
 * measurement y of this sample (non-finite y: xc = x̂), without advancing the observer.
 * md = Φm⁻¹ ld with Φm = ad + ld C the observer's own prediction map, so that
 * x̂[k+1|k] = Φm x̂[k|k] + bd u is exactly qa_gpio_step: the same recursion and poles,
 * the law just uses the estimate one sample fresher (current-estimator form). */
void qa_gpio_current(const qa_gpio *o, qa_real y, qa_real xc[]);
/* The plant the observer sees, the integrator chain with its input, exactly sampled at dt:
 * x[k+1] = phi x[k] + gamma u[k], phi = e^(A0 dt) (phi_ij = dt^(j−i)/(j−i)!, row stride
 * QA_GPIO_MAX_N), gamma = (dt²/2, dt, 0 …): whatever the observer's discretization (for
 * QA_DISC_SAMPLED phi = ad + ld C and gamma = bd; for RK4 and ZOH ad + ld C is not the
 * plant: at the paper's gains its velocity-to-position term is 0.45 dt). */
void qa_gpio_plant(const qa_gpio *o, qa_real phi[], qa_real gamma[]);
/* One sample of that plant, no measurement: x <- phi x + gamma u (n values), an open-loop
 * prediction such as the Smith predictor's over a loop delay; non-finite u counts as 0. */
void qa_gpio_predict(const qa_gpio *o, qa_real x[], qa_real u);
/* Measurement-hold bias of the design: the steady error of ξ̂ (x̂3) per unit speed while
 * the observer tracks a constant-speed ramp with no disturbance, (m/s²) per (m/s). The
 * constant error solves (I − ad) e = ad x0 + ld dt − x1 with x0 = (0, 1, 0 …) and
 * x1 = (dt, 1, 0 …). ≈ 0 for QA_DISC_SAMPLED and Euler; RK4 and ZOH, which hold the
 * measurement over the step, are biased (the paper's gains at 5 ms: ≈ 0.14 s⁻¹). */
int qa_gpio_hold_bias(const qa_gpio *o, qa_real *bias_per_speed);
/* Characteristic polynomial of the discrete error transition ad (n+1 coefficients,
 * c[i] of z^i, c[n] = 1): for tests and diagnostics. */
int qa_gpio_error_charpoly(const qa_gpio *o, qa_real c_out[]);

#endif
