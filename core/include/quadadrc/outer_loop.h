/* The outer ADRC position loop as one object: GPIO observers on x, y, z (eqs. 7–10,
 * 16–21), the direct z law (12), the indirect x–y law (23) with the angle references
 * (24)–(25), and a heading loop for flight controllers whose yaw input is a rate.
 * The paper-model stepper (sim.c), the flight-experiment stepper and the real-time
 * runtime all call this, so the loop is written once. */
#ifndef QUADADRC_OUTER_LOOP_H
#define QUADADRC_OUTER_LOOP_H
#include "quadadrc/qa_types.h"
#include "quadadrc/gpio.h"
#include "quadadrc/control.h"
#include "quadadrc/reference.h"

/* Longest loop delay the outer loop compensates, in controller periods (200 ms at 5 ms). */
#define QA_OUTER_MAX_DELAY 40

typedef struct {
    int r;                         /* extended states, 1..3 */
    qa_real lambda[QA_GPIO_MAX_N]; /* error polynomial coefficients (see gpio.h) */
} qa_observer_gains;

/* Which estimate the laws use: x̂[k|k−1], predicted from the previous sample (the paper,
 * a one-sample delay), or x̂[k|k], corrected with this sample's measurement first
 * (qa_gpio_current; same observer recursion and poles). */
typedef enum { QA_FORM_PREDICTOR = 0, QA_FORM_CURRENT = 1 } qa_estimator_form;
/* What the x–y observers are fed as their known input: the accelerations (13) of the
 * commanded angle references (the paper: the attitude loop's lag is then part of ξ̂), or
 * those of the measured attitude with the applied thrust (ξ̂ is then the disturbance
 * alone). The z observer always uses the measured attitude, eq. (12). */
typedef enum { QA_OBS_INPUT_COMMANDED = 0, QA_OBS_INPUT_ATTITUDE = 1 } qa_observer_input;

typedef struct {
    qa_real period_s;              /* controller sample time Ts */
    int observer_method;           /* qa_discretization */
    qa_observer_gains obs[3];      /* x, y, z */
    qa_adrc_z_params z;            /* controller's mass, k0z, k1z, thrust limits, tilt guard */
    qa_adrc_xy_params xy;          /* k0, k1 per axis, angle limit, u_z guard */
    qa_real k_psi;                 /* heading loop: ψ̇* = k_psi wrap(ψ* − ψ) + ψ̇*_ref (1/s) */
    qa_real yaw_rate_max;          /* |ψ̇*| limit (rad/s) */
    qa_real g;                     /* initial ẑ3 = −g */
    int estimator_form;            /* qa_estimator_form */
    int observer_input;            /* qa_observer_input */
    qa_real inner_lag_s;           /* τ of a first-order model of the attitude loop, 0: none.
                                    * τ > 0: the x–y law leads by τ (its reference
                                    * acceleration gains τ u̇, u̇ from the jerk reference and
                                    * the error dynamics) and, with commanded input, the
                                    * observers are fed the model's response to the
                                    * commanded accelerations */
    qa_real pose_latency_s;        /* age of the pose when it reaches the loop (0: none) */
    qa_real input_latency_s;       /* from the loop's output to the drone (link, FC), 0: none.
                                    * With d = round((pose + input latency) / Ts) > 0 the
                                    * observers estimate the state at the pose's instant,
                                    * fed the inputs of d samples ago, and the laws use that
                                    * estimate predicted over d samples with the inputs sent
                                    * since (a Smith predictor): the state when this output
                                    * lands; the reference is taken input_latency_s ahead
                                    * (Taylor series in its derivatives) */
} qa_outer_params;

typedef struct {
    qa_outer_params p;
    qa_gpio obs[3];
    qa_real u_model[2];            /* the inner-loop model's (u_x, u_y) (inner_lag_s > 0) */
    int delay;                     /* d of pose_latency_s + input_latency_s, samples */
    int head;                      /* u_hist slot of the newest input */
    qa_real u_hist[3][QA_OUTER_MAX_DELAY + 1]; /* inputs sent (commanded; the model's with
                                    * inner_lag_s), newest at head */
} qa_outer;

typedef struct {
    qa_real thrust_n;              /* applied (saturated) F */
    qa_real theta_ref, phi_ref;    /* (24)–(25), saturated */
    qa_real psi_ref;               /* from the reference */
    qa_real yaw_rate_cmd;          /* heading loop output, for rate-commanded yaw */
    qa_real u[3];                  /* applied (u_x, u_y, u_z): what the observers are fed */
    qa_real pos_hat[3], vel_hat[3], xi_hat[3]; /* estimates used by this step */
    int sat_thrust, sat_angle;
} qa_outer_output;

int qa_outer_check(const qa_outer_params *p);
/* Set gains and discretize the observers; estimates start at pos (velocity 0, ẑ3 = −g). */
int qa_outer_init(qa_outer *c, const qa_outer_params *p, const qa_real pos[3], const qa_real vel[3]);
/* Change the compensated loop delay in flight (e.g. to the latency a runtime measured):
 * QA_OK, or the refusal of qa_outer_check for these latencies (the loop is unchanged).
 * The input history is kept, so the next samples use the inputs actually sent. */
int qa_outer_set_latency(qa_outer *c, qa_real pose_latency_s, qa_real input_latency_s);
/* One controller sample. pose = (x, y, z, ψ, θ, φ) measured; fresh = 0 when no new
 * measurement arrived (observers then predict without correction). The laws use the
 * estimates of this instant; the observers then advance with the applied inputs. */
void qa_outer_step(qa_outer *c, const qa_real pose[6], int fresh, const qa_ref_sample *r,
                   qa_outer_output *out);

#endif
