/* Sensing for the flight experiment in silico (EQUATIONS.md §8, issue 4): a seeded
 * random-number generator, motion capture (VICON-like: own sample rate, latency, white
 * Gaussian noise, dropped frames) and the setpoint link (Bluetooth-like: latency,
 * jitter, packet loss, never reordering).
 *
 * All state lives in the structs (fixed-size ring buffers, no heap, no globals, no I/O).
 * Times are in seconds on the caller's clock; the caller calls the capture / send
 * functions at the instants they happen and the read / poll functions whenever the
 * consumer looks. Every random draw comes from the struct's own qa_rng, so a run is a
 * pure function of its parameters and seeds.
 */
#ifndef QUADADRC_SENSING_H
#define QUADADRC_SENSING_H
#include "quadadrc/qa_types.h"
#ifndef QUADADRC_CDEF
#include <stdint.h>
#endif

/* ---- random numbers: xoshiro256** (Blackman & Vigna 2018) seeded by SplitMix64 ---- */
typedef struct {
    uint64_t s[4];
    int has_spare;             /* the polar method yields two normals; one is kept */
    qa_real spare;
} qa_rng;

/* Seed (any value, 0 included): the four state words come from SplitMix64(seed). */
void qa_rng_seed(qa_rng *r, uint64_t seed);
uint64_t qa_rng_next(qa_rng *r);
/* Uniform in [0, 1): 53 (double) or 24 (float) random bits. */
qa_real qa_rng_uniform(qa_rng *r);
/* Standard normal N(0, 1): Marsaglia's polar method. */
qa_real qa_rng_gauss(qa_rng *r);

/* ---- motion capture ---- */
/* frames in flight: (latency_s + jitter_s) * rate_hz <= QA_MOCAP_RING - 2 */
#define QA_MOCAP_RING 64

/* Delivery of a frame = capture + latency_s + jitter_s · U[0, 1), never before the frame
 * captured before it (one wire, one UDP path: no reordering). jitter_s = 0: the fixed
 * latency (and the noise sequence of a run without jitter). */
typedef struct {
    qa_real rate_hz;           /* sample rate (VICON about 200, §8) */
    qa_real latency_s;         /* capture-to-delivery delay, >= 0 (the least one with jitter) */
    qa_real jitter_s;          /* uniform extra delivery delay, >= 0 */
    qa_real pos_noise_m;       /* white Gaussian noise std on x, y, z */
    qa_real ang_noise_rad;     /* white Gaussian noise std on ψ, θ, φ (ψ re-wrapped) */
    qa_real drop_prob;         /* probability a frame is lost, in [0, 1) */
    int seed;
} qa_mocap_params;

typedef struct {
    qa_real t_capture_s;       /* when the pose was sampled (NaN: no frame yet) */
    qa_real pos_m[3];
    qa_real eta_rad[3];        /* (ψ, θ, φ), ZYX */
    int index;                 /* capture number, 0, 1, 2 … (dropped ones included) */
} qa_mocap_frame;

typedef struct {
    qa_mocap_params p;
    qa_rng rng;
    qa_mocap_frame ring[QA_MOCAP_RING]; /* captured, not yet delivered; oldest at head */
    qa_real due_s[QA_MOCAP_RING];       /* each one's delivery time */
    qa_real last_due_s;                 /* the newest frame's: the next is never due before */
    int head, count;
    int next_index;            /* number of the next capture; it is due at next_index / rate */
    int captured, dropped, delivered, overwritten;
    qa_mocap_frame last;       /* the frame the consumer holds */
} qa_mocap;

/* Defaults (guesses for a 12-camera VICON, document them in the scenario): 200 Hz,
 * 5 ms latency, no jitter, 0.5 mm and 0.2° (3.5 mrad) noise, 1 % dropped frames, seed 1. */
void qa_mocap_params_default(qa_mocap_params *p);
int qa_mocap_check(const qa_mocap_params *p);
int qa_mocap_init(qa_mocap *m, const qa_mocap_params *p);
/* Time the next capture is due (s). */
qa_real qa_mocap_next_capture_s(const qa_mocap *m);
/* Sample the true pose at time t if a capture is due (t >= next capture time; a late
 * call samples once, at t, and skips the missed slots). Noise and drop are drawn here.
 * Returns 1 when a frame was taken (dropped or not), 0 when none was due. */
int qa_mocap_capture(qa_mocap *m, qa_real t, const qa_real pos_m[3], const qa_real eta_rad[3]);
/* The consumer looks at time t: the newest frame due (delivered) by t becomes
 * the held frame. Returns 1 when it is newer than the one held before ("fresh"), 0 when
 * there is no new frame (out then repeats the held frame; t_capture_s NaN if none yet). */
int qa_mocap_read(qa_mocap *m, qa_real t, qa_mocap_frame *out);

/* ---- setpoint link ---- */
/* packets in flight; values per packet (RC roll, pitch, throttle, yaw µs) */
#define QA_LINK_QUEUE 32
#define QA_LINK_WIDTH 4

/* Delay of a packet = latency_s + jitter_s · U[0, 1): latency_s is the minimum
 * transport delay, the jitter a uniform extra (mean latency + jitter/2, std
 * jitter/√12; Bluetooth waits for the next connection event). Arrivals are kept in
 * send order (FIFO: a packet never overtakes an earlier one; this binds only when
 * jitter_s exceeds the send period). Each packet is lost independently with
 * loss_prob; the receiver holds the last packet it got. */
typedef struct {
    qa_real latency_s;
    qa_real jitter_s;
    qa_real loss_prob;         /* in [0, 1) */
    int seed;
} qa_link_params;

typedef struct {
    qa_real t_sent_s;
    qa_real t_arrive_s;        /* NaN for the initial (never sent) packet */
    qa_real v[QA_LINK_WIDTH];
    int seq;                   /* send number (lost ones included); -1 initial */
} qa_link_packet;

typedef struct {
    qa_link_params p;
    qa_rng rng;
    qa_link_packet q[QA_LINK_QUEUE]; /* in flight, oldest at head */
    int head, count;
    qa_real last_arrival_s;
    qa_link_packet held;       /* what the receiver holds */
    int sent, lost, delivered, overflowed;
} qa_link;

/* Bluetooth-serial-like defaults: 12 ms + U[0, 6) ms (mean 15 ms), 1.5 % loss, seed 2. */
void qa_link_params_default(qa_link_params *p);
int qa_link_check(const qa_link_params *p);
/* initial: the values the receiver holds before the first packet arrives (may be NULL: 0). */
int qa_link_init(qa_link *l, const qa_link_params *p, const qa_real initial[QA_LINK_WIDTH]);
/* Send v at time t. Returns 1 when the packet is on its way, 0 when it is lost (or the
 * queue is full: counted in overflowed, never with sane settings). */
int qa_link_send(qa_link *l, qa_real t, const qa_real v[QA_LINK_WIDTH]);
/* Receiver looks at time t: every packet with t_arrive <= t is delivered in order and
 * the newest becomes the held one. Returns how many arrived since the last poll (0: the
 * receiver holds its last packet); out (may be NULL) gets the held packet. */
int qa_link_poll(qa_link *l, qa_real t, qa_link_packet *out);

#endif
