/*
 * bfr_controller.c -- the observer (an extended Kalman filter with a fixed-lag replay
 * for late camera frames) and the transverse-linearization controller. The same
 * arithmetic, in the same order, as butterfly_robot.control.observer.LatencyEKF and
 * the package's realistic loop; see bfr_controller.h for the contract.
 */
#include "bfr_controller.h"
#include "bfr_numerics.h"

#include <float.h>
#include <math.h>
#include <stddef.h>
#include <string.h>

#define NX BFR_NX
#define TWO_PI 6.283185307179586
#define HALF_PI 1.5707963267948966
#define MAX_COUNTS 9007199254740992.0 /* 2^53: beyond it counts are not integers */
#define NEWTON_ITER 60

/* The package's realistic-loop simulator builds this file with
 * BFR_SIMULATE_PACKAGE_LOOP defined, to reproduce its Python loop, which has no safe
 * state: faults are still reported in the status, but the torque law stays on. An
 * exported controller never defines it. */
#ifdef BFR_SIMULATE_PACKAGE_LOOP
#define SAFE_STATE_FAULTS 0
#else
#define SAFE_STATE_FAULTS BFR_FAULTS
#endif

static const double control_params[BFR_NP + 1] = BFR_CONTROL_PARAMS;
static const double p0_diag[NX] = BFR_P0_DIAG;
static const double launch_xi[4] = BFR_LAUNCH_XI;

long bfr_context_size(void) { return (long)sizeof(bfr_context); }

/* The generated functions, called with the context's work space. Matrices are
 * column-major, as generated. predict_encoder: predict over one period with the torque
 * u held, then apply the encoder reading theta_meas (rad), in one generated function. */
static int predict_encoder(bfr_context *ctx, double *x, double *p, double u, double theta_meas)
{
    double xn[NX], pn[NX * NX], r = BFR_ENCODER_VARIANCE;
    ctx->arg[0] = x;
    ctx->arg[1] = p;
    ctx->arg[2] = &u;
    ctx->arg[3] = &theta_meas;
    ctx->arg[4] = &r;
    ctx->res[0] = xn;
    ctx->res[1] = pn;
    if (bfr_ekf_step(ctx->arg, ctx->res, ctx->iw, ctx->w, 0) != 0) return -1;
    memcpy(x, xn, sizeof xn);
    memcpy(p, pn, sizeof pn);
    return 0;
}

/* One scalar measurement (row h, innovation, variance r): Joseph-form update. */
static int update_scalar(bfr_context *ctx, double *x, double *p, const double *h, double innov,
                         double r)
{
    double xu[NX], pu[NX * NX];
    ctx->arg[0] = x;
    ctx->arg[1] = p;
    ctx->arg[2] = h;
    ctx->arg[3] = &innov;
    ctx->arg[4] = &r;
    ctx->res[0] = xu;
    ctx->res[1] = pu;
    if (bfr_ekf_update(ctx->arg, ctx->res, ctx->iw, ctx->w, 0) != 0) return -1;
    memcpy(x, xu, sizeof xu);
    memcpy(p, pu, sizeof pu);
    return 0;
}

static int call_camera(bfr_context *ctx, double phi, double *g, double *gp, double *rho)
{
    ctx->arg[0] = &phi;
    ctx->res[0] = g;
    ctx->res[1] = gp;
    ctx->res[2] = rho;
    return bfr_camera(ctx->arg, ctx->res, ctx->iw, ctx->w, 0);
}

#if BFR_ESTIMATE_RADIUS
/* The camera's model on the ball of radius R_b (1 + eps): out = (g, dg/dphi, dg/deps,
 * |rho|, d|rho|/dphi, d|rho|/deps). */
static int call_camera_radius(bfr_context *ctx, double phi, double eps, double out[6])
{
    int i;
    ctx->arg[0] = &phi;
    ctx->arg[1] = &eps;
    for (i = 0; i < 6; ++i) ctx->res[i] = &out[i];
    return bfr_camera_radius(ctx->arg, ctx->res, ctx->iw, ctx->w, 0);
}
#endif

static int call_control(bfr_context *ctx, const double *xi, double *u, double *xperp)
{
    ctx->arg[0] = xi;
    ctx->arg[1] = control_params;
#if BFR_ESTIMATE_RADIUS
    ctx->arg[2] = &ctx->x[NX - 1]; /* the law of the estimated ball (radius error eps) */
#endif
    ctx->res[0] = u;
    ctx->res[1] = xperp;
    return bfr_control(ctx->arg, ctx->res, ctx->iw, ctx->w, 0);
}

static bfr_history_entry *entry(bfr_context *ctx, int i)
{
    return &ctx->history[(ctx->history_head + i) % BFR_HISTORY];
}

static void push(bfr_context *ctx, double theta_meas)
{
    bfr_history_entry *e;
    if (ctx->history_len == BFR_HISTORY) {
        ctx->history_head = (ctx->history_head + 1) % BFR_HISTORY;
        ctx->history_len -= 1;
    }
    e = entry(ctx, ctx->history_len);
    ctx->history_len += 1;
    memcpy(e->x, ctx->x, sizeof e->x);
    memcpy(e->p, ctx->p, sizeof e->p);
    e->u_after = NAN;
    e->theta_meas = theta_meas;
}

/* Apply a frame captured steps_ago periods ago, then replay up to now. */
static int camera_update(bfr_context *ctx, int steps_ago, double wx, double wy)
{
    int idx = ctx->history_len - 1 - steps_ago, j;
    bfr_history_entry *e = entry(ctx, idx);
    double x[NX], p[NX * NX], h[NX] = {0};
    double c = cos(e->theta_meas), s = sin(e->theta_meas);
    double bx = c * wx + s * wy, by = -s * wx + c * wy;
    memcpy(x, e->x, sizeof x);
    memcpy(p, e->p, sizeof p);
#if BFR_ESTIMATE_RADIUS
    {
        /* The angle, then the distance from the axis linearized again at the corrected
         * estimate (sqrt of the sum, as the package: hypot rounds differently). */
        double cam[6], ratio;
        if (call_camera_radius(ctx, x[1], x[NX - 1], cam) != 0) return -1;
        ratio = BFR_CAMERA_NOISE_M / cam[3];
        h[1] = cam[1];
        h[NX - 1] = cam[2];
        if (update_scalar(ctx, x, p, h, remainder(atan2(bx, by) - cam[0], TWO_PI),
                          ratio * ratio) != 0)
            return -1;
        if (call_camera_radius(ctx, x[1], x[NX - 1], cam) != 0) return -1;
        h[1] = cam[4];
        h[NX - 1] = cam[5];
        if (update_scalar(ctx, x, p, h, sqrt(bx * bx + by * by) - cam[3],
                          BFR_CAMERA_NOISE_M * BFR_CAMERA_NOISE_M) != 0)
            return -1;
    }
#else
    {
        double g, gp, rho, innov, r, ratio;
        if (call_camera(ctx, x[1], &g, &gp, &rho) != 0) return -1;
        innov = remainder(atan2(bx, by) - g, TWO_PI);
        ratio = BFR_CAMERA_NOISE_M / rho;
        r = ratio * ratio;
        h[1] = gp;
        if (update_scalar(ctx, x, p, h, innov, r) != 0) return -1;
    }
#endif
    memcpy(e->x, x, sizeof x);
    memcpy(e->p, p, sizeof p);
    for (j = idx + 1; j < ctx->history_len; ++j) {
        bfr_history_entry *ej = entry(ctx, j);
        if (predict_encoder(ctx, x, p, entry(ctx, j - 1)->u_after, ej->theta_meas) != 0)
            return -1;
        memcpy(ej->x, x, sizeof x);
        memcpy(ej->p, p, sizeof p);
    }
    memcpy(ctx->x, x, sizeof x);
    memcpy(ctx->p, p, sizeof p);
    return 0;
}

/* phi with g(phi) = varphi: bracketed Newton, whole turns split off first. */
static int phi_from_varphi(bfr_context *ctx, double varphi, double *phi)
{
    double turns = floor(varphi / TWO_PI);
    double target = varphi - TWO_PI * turns;
    double lo = target - HALF_PI, hi = target + HALF_PI, x = target;
    int it;
    for (it = 0; it < NEWTON_ITER; ++it) {
        double g, gp, rho, f, xn;
        if (call_camera(ctx, x, &g, &gp, &rho) != 0) return -1;
        f = g - target;
        if (f < 0) lo = x;
        if (f > 0) hi = x;
        xn = x - f / gp;
        if (!(xn >= lo && xn <= hi)) xn = 0.5 * (lo + hi);
        if (fabs(xn - x) <= 4 * DBL_EPSILON * fmax(1.0, fabs(x))) {
            *phi = xn + TWO_PI * turns;
            return 0;
        }
        x = xn;
    }
    return -1;
}

int bfr_init(bfr_context *ctx, const double x0[4])
{
    int i;
    if (ctx == NULL) return BFR_FAULT_INPUT;
    memset(ctx, 0, sizeof *ctx);
    if (x0 == NULL) {
        for (i = 0; i < 4; ++i) ctx->x[i] = launch_xi[i];
    } else {
        for (i = 0; i < 4; ++i)
            if (!isfinite(x0[i])) {
                ctx->faults = BFR_FAULT_INPUT;
                return BFR_FAULT_INPUT;
            }
        ctx->x[0] = x0[0];
        ctx->x[2] = x0[2];
        ctx->x[3] = x0[3];
        if (phi_from_varphi(ctx, x0[1], &ctx->x[1]) != 0) {
            ctx->faults = BFR_FAULT_INPUT;
            return BFR_FAULT_INPUT;
        }
    }
    for (i = 0; i < NX; ++i) ctx->p[i * NX + i] = p0_diag[i];
    return BFR_OK;
}

static int finite_state(const bfr_context *ctx)
{
    int i;
    for (i = 0; i < NX; ++i)
        if (!isfinite(ctx->x[i])) return 0;
    for (i = 0; i < NX * NX; ++i)
        if (!isfinite(ctx->p[i])) return 0;
    return 1;
}

static int camera_valid(const bfr_camera_sample *cam, double t_s)
{
    return isfinite(cam->t_capture_s) && isfinite(cam->x_m) && isfinite(cam->y_m) &&
           fabs(cam->x_m) <= BFR_POSITION_LIMIT_M && fabs(cam->y_m) <= BFR_POSITION_LIMIT_M &&
           cam->t_capture_s <= t_s + 0.5 * BFR_CONTROL_PERIOD_S;
}

int bfr_step(bfr_context *ctx, double t_s, double encoder_counts,
             const bfr_camera_sample *camera, bfr_output *out)
{
    int warn = 0, i;
    double u = 0.0, xperp[3] = {NAN, NAN, NAN}, g = NAN, gp = NAN, rho = NAN, xi[4];
    if (out == NULL) return BFR_FAULT_INPUT;
    if (ctx == NULL) {
        memset(out, 0, sizeof *out);
        out->torque_Nm = BFR_SAFE_TORQUE_NM;
        out->status = BFR_FAULT_INPUT;
        return out->status;
    }
    if (!isfinite(t_s) || !isfinite(encoder_counts) || fabs(encoder_counts) > MAX_COUNTS ||
        (ctx->started && !(t_s > ctx->t_prev)))
        ctx->faults |= BFR_FAULT_INPUT;
    if (!(ctx->faults & BFR_FAULT_INPUT)) {
        double theta_meas = encoder_counts * BFR_ENCODER_RAD_PER_COUNT;
        if (!ctx->started) {
            ctx->started = 1;
            ctx->t_last_capture = t_s;
        } else {
            double dt = t_s - ctx->t_prev;
            if (dt < 0.5 * BFR_CONTROL_PERIOD_S || dt > 1.5 * BFR_CONTROL_PERIOD_S)
                warn |= BFR_WARN_TIMING;
            if (ctx->history_len > 0) entry(ctx, ctx->history_len - 1)->u_after = ctx->u_prev;
            if (predict_encoder(ctx, ctx->x, ctx->p, ctx->u_prev, theta_meas) != 0)
                ctx->faults |= BFR_FAULT_DIVERGED;
            push(ctx, theta_meas);
        }
        ctx->t_prev = t_s;
        if (camera != NULL) {
            int accepted = 0;
            if (camera_valid(camera, t_s)) {
                double lag = (t_s - camera->t_capture_s) / BFR_CONTROL_PERIOD_S;
                int steps_ago = (int)floor(lag + 0.5);
                if (steps_ago >= 0 && steps_ago < ctx->history_len) {
                    if (camera_update(ctx, steps_ago, camera->x_m, camera->y_m) != 0)
                        ctx->faults |= BFR_FAULT_DIVERGED;
                    if (camera->t_capture_s > ctx->t_last_capture)
                        ctx->t_last_capture = camera->t_capture_s;
                    accepted = 1;
                }
            }
            if (!accepted) warn |= BFR_WARN_CAMERA_REJECTED;
        }
        if (t_s - ctx->t_last_capture > BFR_CAMERA_TIMEOUT_S) ctx->faults |= BFR_FAULT_CAMERA_LOST;
    }
    for (i = 0; i < 4; ++i) xi[i] = ctx->x[i];
    if (!finite_state(ctx)) {
        ctx->faults |= BFR_FAULT_DIVERGED;
    } else {
#if BFR_ESTIMATE_RADIUS
        /* varphi on the estimated ball's geometry; the law takes its state as it is. */
        double cam[6];
        int cam_status = call_camera_radius(ctx, ctx->x[1], ctx->x[NX - 1], cam);
        g = cam[0];
        (void)gp;
        (void)rho;
#else
        int cam_status = call_camera(ctx, xi[1], &g, &gp, &rho);
#endif
        if (cam_status != 0 || call_control(ctx, xi, &u, xperp) != 0 || !isfinite(u))
            ctx->faults |= BFR_FAULT_DIVERGED;
        else if (!(fabs(xperp[0]) <= BFR_Y_LIMIT_RAD))
            ctx->faults |= BFR_FAULT_DIVERGED;
        if (xi[3] * BFR_DIRECTION <= 0) ctx->faults |= BFR_FAULT_ROLLED_BACK;
    }
    /* Offset-free: the plant receives u + d, so command u - d_hat. */
#if BFR_OFFSET_FREE
    u = u - ctx->x[4];
#endif
    if (ctx->faults & SAFE_STATE_FAULTS) u = BFR_SAFE_TORQUE_NM;
    if (!isfinite(u)) u = 0.0;
    if (u > BFR_TORQUE_LIMIT_NM) {
        u = BFR_TORQUE_LIMIT_NM;
        warn |= BFR_WARN_SATURATED;
    } else if (u < -BFR_TORQUE_LIMIT_NM) {
        u = -BFR_TORQUE_LIMIT_NM;
        warn |= BFR_WARN_SATURATED;
    }
    ctx->u_prev = u;
    out->torque_Nm = u;
    out->state[0] = xi[0];
    out->state[1] = g;
    out->state[2] = xi[2];
    out->state[3] = xi[3];
    out->disturbance_Nm = BFR_OFFSET_FREE ? ctx->x[4] : 0.0;
    out->radius_error = BFR_ESTIMATE_RADIUS ? ctx->x[NX - 1] : 0.0;
    for (i = 0; i < 3; ++i) out->transverse[i] = xperp[i];
    {
        double d = g - BFR_PHASE_ORIGIN_RAD;
        out->phase_rad = d - BFR_PERIOD_RAD * floor(d / BFR_PERIOD_RAD);
    }
    out->status = ctx->faults | warn;
    return out->status;
}
