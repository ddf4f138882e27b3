/*
 * DOP853 with dense output and event location, for the native simulator.
 *
 * A port of scipy.integrate.solve_ivp(method="DOP853", t_eval=..., events=...):
 * the same initial step, error norm (the E3/E5 estimate of Hairer's DOP853),
 * step-size controller, 7th-order dense output, event detection (a sign change
 * between two accepted steps, direction -1, i.e. g falling through zero) and
 * Brent's root finder on the dense output with xtol = rtol = 4 eps. The two
 * routes therefore take the same steps up to rounding (tested).
 *
 * The model comes from CasADi-generated C compiled into the same library:
 *   bfr_rhs(xi, pc, pr, q)     -> xi_dot (4)   closed-loop right-hand side
 *   bfr_events(xi, pc, pr, q)  -> g (BFR_NEV)  event functions
 *   bfr_outputs(xi, pc, pr, q) -> BFR_NOUT    stored series (torque, forces, ...)
 * The Butcher tableau is in bfr_dop853_coefficients.h, written from
 * scipy.integrate._ivp.dop853_coefficients when the library is built.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "bfr_dop853_coefficients.h"

#define N 4
#define BFR_NEV 5
#define BFR_NOUT 6
#define MAX_EVENTS_PER_STEP BFR_NEV

typedef long long casadi_int;
typedef double casadi_real;

int bfr_rhs(const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w, int mem);
int bfr_rhs_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);
int bfr_events(const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w,
               int mem);
int bfr_events_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw, casadi_int *sz_w);
int bfr_outputs(const casadi_real **arg, casadi_real **res, casadi_int *iw, casadi_real *w,
                int mem);
int bfr_outputs_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw,
                     casadi_int *sz_w);

/* Status codes, mirrored in _native.py. */
enum {
    BFR_DONE = 0,
    BFR_TERMINAL = 1,
    BFR_STEP_TOO_SMALL = -1,
    BFR_NONFINITE = -2,
    BFR_ABORTED = -3,
    BFR_NO_MEMORY = -4,
    BFR_MODEL_FAILED = -5
};

typedef int (*bfr_progress)(double t);

typedef struct {
    const double *pc, *pr, *q;
    const casadi_real **arg;
    casadi_real **res;
    casadi_int *iw;
    casadi_real *w;
    long nfev;
    int failed;
} Model;

/* Work arrays large enough for the three generated functions; 0 if out of memory. */
static int model_init(Model *m, const double *pc, const double *pr, const double *q) {
    casadi_int sz[3][4], n[4] = {1, 1, 1, 1};
    bfr_rhs_work(&sz[0][0], &sz[0][1], &sz[0][2], &sz[0][3]);
    bfr_events_work(&sz[1][0], &sz[1][1], &sz[1][2], &sz[1][3]);
    bfr_outputs_work(&sz[2][0], &sz[2][1], &sz[2][2], &sz[2][3]);
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 4; j++)
            if (sz[i][j] > n[j]) n[j] = sz[i][j];
    if (n[0] < 4) n[0] = 4;
    memset(m, 0, sizeof *m);
    m->pc = pc;
    m->pr = pr;
    m->q = q;
    m->arg = calloc((size_t)n[0], sizeof *m->arg);
    m->res = calloc((size_t)n[1], sizeof *m->res);
    m->iw = calloc((size_t)n[2], sizeof *m->iw);
    m->w = calloc((size_t)n[3], sizeof *m->w);
    return m->arg && m->res && m->iw && m->w;
}

static void model_free(Model *m) {
    free(m->arg);
    free(m->res);
    free(m->iw);
    free(m->w);
}

static void call(Model *m,
                 int (*fn)(const casadi_real **, casadi_real **, casadi_int *, casadi_real *, int),
                 const double *xi, double *out) {
    m->arg[0] = xi;
    m->arg[1] = m->pc;
    m->arg[2] = m->pr;
    m->arg[3] = m->q;
    m->res[0] = out;
    if (fn(m->arg, m->res, m->iw, m->w, 0) != 0) m->failed = 1;
}

static void rhs(Model *m, const double *xi, double *out) {
    m->nfev++;
    call(m, bfr_rhs, xi, out);
}

static double rms(const double *x) {
    double s = 0.0;
    for (int i = 0; i < N; i++) s += x[i] * x[i];
    return sqrt(s) / sqrt((double)N);
}

static int all_finite(const double *x) {
    for (int i = 0; i < N; i++)
        if (!isfinite(x[i])) return 0;
    return 1;
}

/* scipy.integrate._ivp.common.select_initial_step with order = 7. */
static double initial_step(Model *m, double t0, const double *y0, double t_bound,
                           double max_step, const double *f0, double rtol, double atol) {
    double interval = fabs(t_bound - t0), scale[N], tmp[N], y1[N], f1[N];
    if (interval == 0.0) return 0.0;
    for (int i = 0; i < N; i++) scale[i] = atol + fabs(y0[i]) * rtol;
    for (int i = 0; i < N; i++) tmp[i] = y0[i] / scale[i];
    double d0 = rms(tmp);
    for (int i = 0; i < N; i++) tmp[i] = f0[i] / scale[i];
    double d1 = rms(tmp);
    double h0 = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
    if (h0 > interval) h0 = interval;
    for (int i = 0; i < N; i++) y1[i] = y0[i] + h0 * f0[i];
    rhs(m, y1, f1);
    for (int i = 0; i < N; i++) tmp[i] = (f1[i] - f0[i]) / scale[i];
    double d2 = rms(tmp) / h0;
    double h1 = (d1 <= 1e-15 && d2 <= 1e-15) ? fmax(1e-6, h0 * 1e-3)
                                             : pow(0.01 / fmax(d1, d2), 1.0 / 8.0);
    double h = fmin(100 * h0, h1);
    h = fmin(h, interval);
    return fmin(h, max_step);
}

/* The 7th-order interpolant of one step: y(t_old + x h). */
typedef struct {
    double t_old, h, y_old[N], F[BFR_INTERPOLATOR_POWER][N];
} Dense;

static void dense_eval(const Dense *d, double t, double *y) {
    double x = (t - d->t_old) / d->h;
    for (int i = 0; i < N; i++) y[i] = 0.0;
    for (int k = 0; k < BFR_INTERPOLATOR_POWER; k++) {
        const double *f = d->F[BFR_INTERPOLATOR_POWER - 1 - k];
        double factor = (k % 2 == 0) ? x : 1.0 - x;
        for (int i = 0; i < N; i++) y[i] = (y[i] + f[i]) * factor;
    }
    for (int i = 0; i < N; i++) y[i] += d->y_old[i];
}

static double event_at(Model *m, const Dense *d, int k, double t) {
    double y[N], g[BFR_NEV];
    dense_eval(d, t, y);
    call(m, bfr_events, y, g);
    return g[k];
}

/* Brent's method as in scipy.optimize.brentq (xtol, rtol, 100 iterations). */
static double brent(Model *m, const Dense *d, int k, double xa, double xb) {
    const double eps = 2.220446049250313e-16, xtol = 4 * eps, rtol = 4 * eps;
    double xpre = xa, xcur = xb, xblk = 0.0, fblk = 0.0, spre = 0.0, scur = 0.0;
    double fpre = event_at(m, d, k, xpre), fcur = event_at(m, d, k, xcur);
    if (fpre == 0) return xpre;
    if (fcur == 0) return xcur;
    for (int i = 0; i < 100; i++) {
        if (fpre != 0 && fcur != 0 && (signbit(fpre) != signbit(fcur))) {
            xblk = xpre;
            fblk = fpre;
            spre = scur = xcur - xpre;
        }
        if (fabs(fblk) < fabs(fcur)) {
            xpre = xcur;
            xcur = xblk;
            xblk = xpre;
            fpre = fcur;
            fcur = fblk;
            fblk = fpre;
        }
        double delta = (xtol + rtol * fabs(xcur)) / 2;
        double sbis = (xblk - xcur) / 2;
        if (fcur == 0 || fabs(sbis) < delta) return xcur;
        if (fabs(spre) > delta && fabs(fcur) < fabs(fpre)) {
            double stry;
            if (xpre == xblk) {
                stry = -fcur * (xcur - xpre) / (fcur - fpre);
            } else {
                double dpre = (fpre - fcur) / (xpre - xcur);
                double dblk = (fblk - fcur) / (xblk - xcur);
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre));
            }
            if (2 * fabs(stry) < fmin(fabs(spre), 3 * fabs(sbis) - delta)) {
                spre = scur;
                scur = stry;
            } else {
                spre = sbis;
                scur = sbis;
            }
        } else {
            spre = sbis;
            scur = sbis;
        }
        xpre = xcur;
        fpre = fcur;
        xcur += (fabs(scur) > delta) ? scur : (sbis > 0 ? delta : -delta);
        fcur = event_at(m, d, k, xcur);
    }
    return xcur;
}

static void build_dense(Model *m, Dense *d, double K[BFR_N_STAGES_EXTENDED][N], double t_old,
                        const double *y_old, double h, const double *y, const double *f) {
    for (int s = BFR_N_STAGES + 1; s < BFR_N_STAGES_EXTENDED; s++) {
        double yy[N];
        for (int i = 0; i < N; i++) {
            double acc = 0.0;
            for (int j = 0; j < s; j++) acc += K[j][i] * BFR_A[s][j];
            yy[i] = y_old[i] + acc * h;
        }
        rhs(m, yy, K[s]);
    }
    d->t_old = t_old;
    d->h = h;
    for (int i = 0; i < N; i++) {
        double dy = y[i] - y_old[i];
        d->y_old[i] = y_old[i];
        d->F[0][i] = dy;
        d->F[1][i] = h * K[0][i] - dy;
        d->F[2][i] = 2 * dy - h * (f[i] + K[0][i]);
        for (int r = 0; r < 4; r++) {
            double acc = 0.0;
            for (int j = 0; j < BFR_N_STAGES_EXTENDED; j++) acc += BFR_D[r][j] * K[j][i];
            d->F[3 + r][i] = h * acc;
        }
    }
}

/*
 * Integrate from t0 to tf. ev_mode[k]: 0 off, 1 recorded, 2 terminal (ends the run).
 * Samples at t_eval (ascending, within [t0, tf]) go to y_eval (row-major n x 4).
 * Events go to ev_t, ev_y (row-major), ev_kind, up to ev_cap of them; *n_ev counts
 * all that were found (it may exceed ev_cap). Returns a status code.
 */
int bfr_integrate(const double *pc, const double *pr, const double *q, const int *ev_mode,
                  double t0, double tf, const double *y0, double rtol, double atol,
                  double max_step, const double *t_eval, long n_eval, double *y_eval,
                  long *n_eval_done, double *ev_t, double *ev_y, int *ev_kind, long ev_cap,
                  long *n_ev, long *nfev, long *n_steps, double *t_end, double *y_end,
                  bfr_progress progress, long progress_every) {
    Model m;
    if (!model_init(&m, pc, pr, q)) {
        model_free(&m);
        return BFR_NO_MEMORY;
    }

    double K[BFR_N_STAGES_EXTENDED][N], y[N], f[N], y_new[N], f_new[N], g[BFR_NEV],
        g_new[BFR_NEV];
    Dense dense;
    int status = BFR_DONE;
    long i_eval = 0, steps = 0;
    *n_ev = 0;
    double t = t0;
    memcpy(y, y0, sizeof y);
    rhs(&m, y, f);
    call(&m, bfr_events, y, g);
    double h_abs = initial_step(&m, t, y, tf, max_step, f, rtol, atol);
    const double exponent = -1.0 / 8.0;

    while (1) {
        if (m.failed) {
            status = BFR_MODEL_FAILED;
            break;
        }
        if (!all_finite(f)) {
            status = BFR_NONFINITE;
            break;
        }
        /* One accepted step (RungeKutta._step_impl). */
        double min_step = 10 * fabs(nextafter(t, INFINITY) - t);
        if (h_abs > max_step)
            h_abs = max_step;
        else if (h_abs < min_step)
            h_abs = min_step;
        int rejected = 0, accepted = 0;
        double h = 0.0, t_new = t;
        while (!accepted) {
            if (h_abs < min_step) {
                status = BFR_STEP_TOO_SMALL;
                break;
            }
            t_new = t + h_abs;
            if (t_new - tf > 0) t_new = tf;
            h = t_new - t;
            h_abs = fabs(h);
            memcpy(K[0], f, sizeof f);
            for (int s = 1; s < BFR_N_STAGES; s++) {
                double yy[N];
                for (int i = 0; i < N; i++) {
                    double acc = 0.0;
                    for (int j = 0; j < s; j++) acc += K[j][i] * BFR_A[s][j];
                    yy[i] = y[i] + acc * h;
                }
                rhs(&m, yy, K[s]);
            }
            for (int i = 0; i < N; i++) {
                double acc = 0.0;
                for (int j = 0; j < BFR_N_STAGES; j++) acc += K[j][i] * BFR_B[j];
                y_new[i] = y[i] + h * acc;
            }
            rhs(&m, y_new, f_new);
            memcpy(K[BFR_N_STAGES], f_new, sizeof f_new);
            if (!all_finite(y_new) || !all_finite(f_new)) {
                /* scipy would shrink the step on a NaN norm only by chance; say it. */
                status = BFR_NONFINITE;
                break;
            }
            double e5 = 0.0, e3 = 0.0;
            for (int i = 0; i < N; i++) {
                double scale = atol + fmax(fabs(y[i]), fabs(y_new[i])) * rtol;
                double a5 = 0.0, a3 = 0.0;
                for (int j = 0; j <= BFR_N_STAGES; j++) {
                    a5 += K[j][i] * BFR_E5[j];
                    a3 += K[j][i] * BFR_E3[j];
                }
                a5 /= scale;
                a3 /= scale;
                e5 += a5 * a5;
                e3 += a3 * a3;
            }
            double err = 0.0;
            if (!(e5 == 0 && e3 == 0)) err = fabs(h) * e5 / sqrt((e5 + 0.01 * e3) * N);
            if (err < 1) {
                double factor = (err == 0) ? 10.0 : fmin(10.0, 0.9 * pow(err, exponent));
                if (rejected) factor = fmin(1.0, factor);
                h_abs *= factor;
                accepted = 1;
            } else {
                h_abs *= fmax(0.2, 0.9 * pow(err, exponent));
                rejected = 1;
            }
        }
        if (!accepted) break;
        steps++;
        double t_old = t, y_old[N];
        memcpy(y_old, y, sizeof y);
        t = t_new;
        memcpy(y, y_new, sizeof y);
        memcpy(f, f_new, sizeof f);
        int have_dense = 0;

        /* Events (solve_ivp's find_active_events and handle_events). */
        double t_stop = t;
        int terminate = 0;
        call(&m, bfr_events, y, g_new);
        int active[MAX_EVENTS_PER_STEP], n_active = 0;
        for (int k = 0; k < BFR_NEV; k++)
            if (ev_mode[k] && g[k] >= 0 && g_new[k] <= 0) active[n_active++] = k;
        if (n_active > 0) {
            build_dense(&m, &dense, K, t_old, y_old, h, y, f);
            have_dense = 1;
            double roots[MAX_EVENTS_PER_STEP];
            for (int a = 0; a < n_active; a++)
                roots[a] = brent(&m, &dense, active[a], t_old, t);
            for (int a = 1; a < n_active; a++) /* insertion sort by time */
                for (int b = a; b > 0 && roots[b] < roots[b - 1]; b--) {
                    double tr = roots[b];
                    roots[b] = roots[b - 1];
                    roots[b - 1] = tr;
                    int ka = active[b];
                    active[b] = active[b - 1];
                    active[b - 1] = ka;
                }
            int keep = n_active;
            for (int a = 0; a < n_active; a++)
                if (ev_mode[active[a]] == 2) {
                    keep = a + 1;
                    terminate = 1;
                    break;
                }
            for (int a = 0; a < keep; a++) {
                if (*n_ev < ev_cap) {
                    ev_t[*n_ev] = roots[a];
                    ev_kind[*n_ev] = active[a];
                    dense_eval(&dense, roots[a], ev_y + N * (*n_ev));
                }
                (*n_ev)++;
            }
            if (terminate) t_stop = roots[keep - 1];
        }
        memcpy(g, g_new, sizeof g);

        /* Samples up to t_stop (t_eval points equal to it included). */
        if (i_eval < n_eval && t_eval[i_eval] <= t_stop) {
            if (!have_dense) {
                build_dense(&m, &dense, K, t_old, y_old, h, y, f);
                have_dense = 1;
            }
            while (i_eval < n_eval && t_eval[i_eval] <= t_stop) {
                dense_eval(&dense, t_eval[i_eval], y_eval + N * i_eval);
                i_eval++;
            }
        }
        if (terminate) {
            status = BFR_TERMINAL;
            t = t_stop;
            dense_eval(&dense, t_stop, y);
            break;
        }
        if (t - tf >= 0) break;
        if (progress && progress_every > 0 && steps % progress_every == 0 && progress(t)) {
            status = BFR_ABORTED;
            break;
        }
    }
    *n_eval_done = i_eval;
    *nfev = m.nfev;
    *n_steps = steps;
    *t_end = t;
    memcpy(y_end, y, sizeof y);
    model_free(&m);
    return status;
}

/* The stored series at n states (row-major n x 4 in, n x BFR_NOUT out). */
int bfr_series(const double *pc, const double *pr, const double *q, const double *xs, long n,
               double *out) {
    Model m;
    if (!model_init(&m, pc, pr, q)) {
        model_free(&m);
        return BFR_NO_MEMORY;
    }
    for (long k = 0; k < n && !m.failed; k++) call(&m, bfr_outputs, xs + N * k, out + BFR_NOUT * k);
    model_free(&m);
    return m.failed ? BFR_MODEL_FAILED : BFR_DONE;
}

/* n evaluations of the closed-loop right-hand side at xi (for the benchmark). */
int bfr_rhs_loop(const double *pc, const double *pr, const double *xi, long n, double *out) {
    const double q[3] = {0.0, 0.0, 0.0};
    Model m;
    if (!model_init(&m, pc, pr, q)) {
        model_free(&m);
        return BFR_NO_MEMORY;
    }
    for (long k = 0; k < n; k++) rhs(&m, xi, out);
    model_free(&m);
    return m.failed ? BFR_MODEL_FAILED : BFR_DONE;
}
