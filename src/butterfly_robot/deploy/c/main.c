/*
 * main.c -- the exported controller on a line protocol, for a quick test on the robot's
 * computer or for a driver written in any language.
 *
 * In (stdin), one line per control period, fields separated by spaces or tabs:
 *     t_s encoder_counts                           (no camera sample this period)
 *     t_s encoder_counts t_capture_s x_m y_m       (a camera sample arrived)
 * Blank lines and lines starting with '#' are skipped.
 * Out (stdout), one line per input line that was read:
 *     t_s torque_Nm status theta varphi theta_dot varphi_dot y y_dot I phase
 * A malformed line gets no output line; it is reported on stderr with its number, and
 * the count of malformed lines is printed on stderr at the end (exit status 3 if any).
 */
#include "bfr_controller.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define LINE_MAX_CHARS 1024

int main(void)
{
    static bfr_context ctx; /* static storage: no heap, and not on a small stack */
    char line[LINE_MAX_CHARS];
    long lineno = 0, malformed = 0;
    bfr_output out;
    if (bfr_init(&ctx, NULL) != BFR_OK) {
        fprintf(stderr, "bfr_init failed\n");
        return 2;
    }
    while (fgets(line, sizeof line, stdin) != NULL) {
        double v[5];
        int n = 0;
        char *p = line, *end;
        bfr_camera_sample cam;
        ++lineno;
        if (strchr(line, '\n') == NULL && !feof(stdin)) {
            int c;
            while ((c = getchar()) != '\n' && c != EOF) {
            }
            fprintf(stderr, "line %ld: longer than %d characters\n", lineno, LINE_MAX_CHARS - 2);
            ++malformed;
            continue;
        }
        while (*p == ' ' || *p == '\t') ++p;
        if (*p == '\n' || *p == '\r' || *p == '\0' || *p == '#') continue;
        while (n < 5) {
            v[n] = strtod(p, &end);
            if (end == p) break;
            ++n;
            p = end;
        }
        while (*p == ' ' || *p == '\t' || *p == '\r' || *p == '\n') ++p;
        if ((n != 2 && n != 5) || *p != '\0') {
            fprintf(stderr, "line %ld: expected 2 or 5 numbers\n", lineno);
            ++malformed;
            continue;
        }
        cam.t_capture_s = n == 5 ? v[2] : 0.0;
        cam.x_m = n == 5 ? v[3] : 0.0;
        cam.y_m = n == 5 ? v[4] : 0.0;
        bfr_step(&ctx, v[0], v[1], n == 5 ? &cam : NULL, &out);
        printf("%.17g %.17g %d %.17g %.17g %.17g %.17g %.17g %.17g %.17g %.17g\n", v[0],
               out.torque_Nm, out.status, out.state[0], out.state[1], out.state[2],
               out.state[3], out.transverse[0], out.transverse[1], out.transverse[2],
               out.phase_rad);
    }
    if (malformed > 0) {
        fprintf(stderr, "%ld malformed line(s)\n", malformed);
        return 3;
    }
    return 0;
}
