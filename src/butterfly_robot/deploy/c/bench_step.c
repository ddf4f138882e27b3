/*
 * bench_step.c -- time bfr_step over many steps (`butterfly-robot bench`). Not part
 * of an exported folder. Reads recorded inputs (binary doubles, 5 per step:
 * t_s, encoder_counts, t_capture_s or NaN, x_m, y_m) from argv[1], cycles through them
 * argv[2] times in total (re-initializing at each cycle), and prints the median and
 * the 99.9th percentile of the step time in nanoseconds.
 */
#define _POSIX_C_SOURCE 199309L
#include "bfr_controller.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv)
{
    static bfr_context ctx;
    FILE *fh;
    long n_in = 0, steps, i, k = 0;
    double *in, *dt, sink = 0.0;
    bfr_output out;
    if (argc != 3) return 2;
    steps = atol(argv[2]);
    fh = fopen(argv[1], "rb");
    if (!fh) return 2;
    fseek(fh, 0, SEEK_END);
    n_in = ftell(fh) / (long)(5 * sizeof(double));
    fseek(fh, 0, SEEK_SET);
    in = malloc((size_t)n_in * 5 * sizeof(double)); /* the benchmark's own buffers */
    dt = malloc((size_t)steps * sizeof(double));
    if (!in || !dt || fread(in, sizeof(double), (size_t)n_in * 5, fh) != (size_t)n_in * 5)
        return 2;
    fclose(fh);
    bfr_init(&ctx, NULL);
    for (i = 0; i < steps; ++i, ++k) {
        struct timespec a, b;
        const double *r;
        bfr_camera_sample cam;
        if (k == n_in) {
            k = 0;
            bfr_init(&ctx, NULL);
        }
        r = in + 5 * k;
        cam.t_capture_s = r[2];
        cam.x_m = r[3];
        cam.y_m = r[4];
        clock_gettime(CLOCK_MONOTONIC, &a);
        bfr_step(&ctx, r[0], r[1], isnan(r[2]) ? NULL : &cam, &out);
        clock_gettime(CLOCK_MONOTONIC, &b);
        sink += out.torque_Nm;
        dt[i] = (double)(b.tv_sec - a.tv_sec) * 1e9 + (double)(b.tv_nsec - a.tv_nsec);
    }
    qsort(dt, (size_t)steps, sizeof(double), cmp);
    printf("%.1f %.1f %.3g\n", dt[steps / 2], dt[(long)(0.999 * (double)(steps - 1))], sink);
    free(in);
    free(dt);
    return 0;
}
