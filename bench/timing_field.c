/* Native timing of one CasADi function f(z, P) -> dz, linked with its generated C.
 *
 * Usage: timing_field INPUT_FILE N_EVALUATIONS REPETITIONS
 *
 * INPUT_FILE holds the little-endian doubles of z then P (the sizes are the function's
 * own, from its sparsity). bench/field.py generates the function's C as
 * "hz_loop_field" (the compiled stepper's name) and compiles it with this file.
 * One repetition evaluates the function N_EVALUATIONS times at the same input, adding a
 * vanishing multiple of the previous output to z so the compiler cannot hoist the call;
 * the best (minimum) repetition is reported. Output: one JSON line with ns per
 * evaluation and the output at the input (for the bench's agreement check).
 */
#define _POSIX_C_SOURCE 200809L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

typedef long long int casadi_int;
typedef double casadi_real;

int hz_loop_field(const casadi_real **arg, casadi_real **res, casadi_int *iw,
                  casadi_real *w, int mem);
int hz_loop_field_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw,
                       casadi_int *sz_w);
const casadi_int *hz_loop_field_sparsity_in(casadi_int i);
const casadi_int *hz_loop_field_sparsity_out(casadi_int i);

static casadi_int numel(const casadi_int *sp) { return sp[0] * sp[1]; }

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

int main(int argc, char **argv) {
    if (argc != 4) {
        fprintf(stderr, "usage: timing_field INPUT_FILE N_EVALUATIONS REPETITIONS\n");
        return 1;
    }
    long n_eval = atol(argv[2]), reps = atol(argv[3]);
    casadi_int nz = numel(hz_loop_field_sparsity_in(0));
    casadi_int nP = numel(hz_loop_field_sparsity_in(1));
    casadi_int nout = numel(hz_loop_field_sparsity_out(0));
    double *z = malloc(sizeof(double) * nz), *P = malloc(sizeof(double) * nP);
    double *dz = malloc(sizeof(double) * nout), *first = malloc(sizeof(double) * nout);
    FILE *f = fopen(argv[1], "rb");
    if (!f || fread(z, sizeof(double), nz, f) != (size_t)nz ||
        fread(P, sizeof(double), nP, f) != (size_t)nP) {
        fprintf(stderr, "timing_field: cannot read %s\n", argv[1]);
        return 1;
    }
    fclose(f);
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    hz_loop_field_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    const casadi_real **arg = malloc(sizeof(casadi_real *) * (sz_arg > 2 ? sz_arg : 2));
    casadi_real **res = malloc(sizeof(casadi_real *) * (sz_res > 1 ? sz_res : 1));
    casadi_int *iw = malloc(sizeof(casadi_int) * (sz_iw + 1));
    casadi_real *w = malloc(sizeof(casadi_real) * (sz_w + 1));
    arg[0] = z;
    arg[1] = P;
    res[0] = dz;
    if (hz_loop_field(arg, res, iw, w, 0)) return 1;
    for (casadi_int i = 0; i < nout; ++i) first[i] = dz[i];
    double best = 1e300;
    for (long r = 0; r < reps; ++r) {
        double t0 = now();
        for (long k = 0; k < n_eval; ++k) {
            z[0] += 1e-300 * dz[0];
            hz_loop_field(arg, res, iw, w, 0);
        }
        double t = now() - t0;
        if (t < best) best = t;
    }
    printf("{\"ns_per_evaluation\": %.3f, \"output\": [", 1e9 * best / n_eval);
    for (casadi_int i = 0; i < nout; ++i) printf("%s%.17g", i ? ", " : "", first[i]);
    printf("]}\n");
    return 0;
}
