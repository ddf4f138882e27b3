/*
 * bfr_controller.h -- the Butterfly robot's orbit-stabilizing controller and observer.
 *
 * Written by `butterfly-robot export-controller`; the numbers of this motion (orbit,
 * gains, model, observer noise levels, limits) are in bfr_config.h, the generated
 * numerics in bfr_numerics.c. Plain C99, libm only, no heap, no global mutable state:
 * everything lives in a caller-owned bfr_context, so several robots can run in one
 * process (one context each) and the code is reentrant.
 *
 * Conventions (SI units throughout)
 * ---------------------------------
 *   theta       frame angle (rad), counter-clockwise positive, accumulates over turns;
 *               theta = encoder_counts * BFR_ENCODER_RAD_PER_COUNT (zero the encoder at
 *               theta = 0).
 *   varphi      polar angle of the ball centre in the frame (rad), measured from the
 *               frame's +y axis towards +x: varphi = atan2(x_b, y_b) in frame axes.
 *   torque      motor torque on the frame (N m), counter-clockwise positive.
 *   camera x, y ball centre in the world frame (m), origin on the axle, +y up when
 *               theta = 0 (the frame's axes at theta = 0).
 *
 * Timing
 * ------
 *   Call bfr_step once per control period, BFR_CONTROL_PERIOD_S (s), with the time of
 *   the encoder reading. The observer predicts over exactly one period per call; the
 *   time is used for the camera's latency and the camera watchdog, and a period more
 *   than 50 % off the nominal one raises BFR_WARN_TIMING.
 *
 * Safe behaviour
 * --------------
 *   A fault latches: from the call that detects it until the next bfr_init, the torque
 *   is BFR_SAFE_TORQUE_NM and out->status has the fault's bit. Faults:
 *     BFR_FAULT_CAMERA_LOST  no camera sample captured for BFR_CAMERA_TIMEOUT_S (s);
 *     BFR_FAULT_INPUT        t_s or encoder_counts non-finite, |counts| > 2^53, or
 *                            t_s not increasing;
 *     BFR_FAULT_ROLLED_BACK  the estimated varphi_dot has the opposite sign of the
 *                            designed motion (the ball stopped or rolls back);
 *     BFR_FAULT_DIVERGED     the estimate or its covariance is non-finite, or
 *                            |y| > BFR_Y_LIMIT_RAD (the frame is far off the orbit).
 *   Warnings do not change the torque law:
 *     BFR_WARN_SATURATED     the torque was clamped to +-BFR_TORQUE_LIMIT_NM;
 *     BFR_WARN_CAMERA_REJECTED  the sample was non-finite, farther than
 *                            BFR_POSITION_LIMIT_M from the axle, captured in the future
 *                            or older than the observer's buffer (it is ignored);
 *     BFR_WARN_TIMING        t_s - previous t_s is outside [0.5, 1.5] periods.
 *   The torque is always finite and within +-BFR_TORQUE_LIMIT_NM.
 */
#ifndef BFR_CONTROLLER_H
#define BFR_CONTROLLER_H

#include "bfr_config.h"

#ifdef __cplusplus
extern "C" {
#endif

#define BFR_OK 0
#define BFR_FAULT_CAMERA_LOST 1
#define BFR_FAULT_INPUT 2
#define BFR_FAULT_ROLLED_BACK 4
#define BFR_FAULT_DIVERGED 8
#define BFR_FAULTS 15
#define BFR_WARN_SATURATED 256
#define BFR_WARN_CAMERA_REJECTED 512
#define BFR_WARN_TIMING 1024

/* One camera frame: the ball centre in world axes (m) and the time it was captured
 * (s, on the clock of t_s). It may arrive up to BFR_MAX_LATENCY_S late. */
typedef struct {
    double t_capture_s;
    double x_m;
    double y_m;
} bfr_camera_sample;

/* What one control step returns. */
typedef struct {
    double torque_Nm;     /* to send to the drive; finite, |torque| <= BFR_TORQUE_LIMIT_NM */
    double state[4];      /* estimate: theta (rad), varphi (rad), theta_dot, varphi_dot (rad/s) */
    double disturbance_Nm; /* estimated disturbance torque d (0 without offset-free part) */
    double radius_error;  /* estimated relative ball-radius error eps (0 without it) */
    double transverse[3]; /* y (rad), y_dot (rad/s), I (rad^2/s^2) at the estimate */
    double phase_rad;     /* varphi - BFR_PHASE_ORIGIN_RAD modulo BFR_PERIOD_RAD, in [0, period) */
    int status;           /* BFR_OK or an OR of the BFR_FAULT_* and BFR_WARN_* bits */
} bfr_output;

/* One step of the observer's fixed-lag buffer (private to the implementation). */
typedef struct {
    double x[BFR_NX];
    double p[BFR_NX * BFR_NX];
    double u_after;       /* torque applied after this step (N m) */
    double theta_meas;    /* encoder reading of this step (rad) */
} bfr_history_entry;

/* All state of one controller; owned by the caller, filled by bfr_init. */
typedef struct {
    double x[BFR_NX];                 /* estimate (theta, phi, theta_dot, varphi_dot[, d][, eps]) */
    double p[BFR_NX * BFR_NX];        /* its covariance, column-major */
    bfr_history_entry history[BFR_HISTORY];
    int history_len;                  /* entries in use, newest at (head + len - 1) */
    int history_head;
    int started;                      /* 0 until the first bfr_step */
    int faults;                       /* latched BFR_FAULT_* bits */
    double u_prev;                    /* torque returned by the last step (N m) */
    double t_prev;                    /* t_s of the last step (s) */
    double t_last_capture;            /* capture time of the last accepted sample (s) */
    /* work space of the generated numerics */
    const double *arg[BFR_SZ_ARG];
    double *res[BFR_SZ_RES];
    long long iw[BFR_SZ_IW];
    double w[BFR_SZ_W];
} bfr_context;

/* Start (or restart) a controller. x0: the initial state (theta, varphi, theta_dot,
 * varphi_dot) in rad and rad/s, or NULL for the designed launch state
 * BFR_LAUNCH_STATE. Returns BFR_OK, or BFR_FAULT_INPUT if ctx is NULL or x0 is not
 * finite (ctx then stays faulted). */
int bfr_init(bfr_context *ctx, const double x0[4]);

/* One control period. t_s: time of this encoder reading (s), increasing.
 * encoder_counts: the frame encoder (counts, an integer value; a double so a faulty
 * driver's NaN is caught). camera: a sample that arrived since the last call, or NULL.
 * out: filled on every call (never NULL). Returns out->status. */
int bfr_step(bfr_context *ctx, double t_s, double encoder_counts,
             const bfr_camera_sample *camera, bfr_output *out);

/* sizeof(bfr_context), for bindings that allocate it themselves. */
long bfr_context_size(void);

#ifdef __cplusplus
}
#endif

#endif /* BFR_CONTROLLER_H */
