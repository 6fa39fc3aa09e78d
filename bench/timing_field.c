/* Native timing of a closed loop's field evaluation dz = f(z, P).
 *
 * Usage: timing_field INPUT_FILE N_EVALUATIONS REPETITIONS
 *
 * INPUT_FILE holds the little-endian doubles of z then P. Two builds (bench/field.py):
 * - with -DHZ_LOOP_SOURCE='"loop.c"' this file includes the stepper library's C text
 *   (synth.sim.stepper.loop_source) and times its own field evaluation, hz_field: the
 *   phase, the C phase-curve series and the CasADi field, as DOP853 calls it;
 * - without, it links a bare CasADi function "hz_loop_field"(z, P) (the form of
 *   checkouts whose field held the series itself), sizes from its sparsity.
 * One repetition evaluates the field N_EVALUATIONS times at the same input, adding a
 * vanishing multiple of the previous output to z so the compiler cannot hoist the call;
 * the best (minimum) repetition is reported. Output: one JSON line with ns per
 * evaluation and the output at the input (for the bench's agreement check).
 */
#define _POSIX_C_SOURCE 200809L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#ifdef HZ_LOOP_SOURCE
#include HZ_LOOP_SOURCE
#else
typedef long long int casadi_int;
typedef double casadi_real;

int hz_loop_field(const casadi_real **arg, casadi_real **res, casadi_int *iw,
                  casadi_real *w, int mem);
int hz_loop_field_work(casadi_int *sz_arg, casadi_int *sz_res, casadi_int *sz_iw,
                       casadi_int *sz_w);
const casadi_int *hz_loop_field_sparsity_in(casadi_int i);
const casadi_int *hz_loop_field_sparsity_out(casadi_int i);

static casadi_int numel(const casadi_int *sp) { return sp[0] * sp[1]; }
#endif

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

#ifdef HZ_LOOP_SOURCE
typedef hz_work evaluator;

/* z then P from the file; the state size is the library's, P the rest of the file. */
static int setup(evaluator *e, const char *path, double **z, long *nz, long *nout) {
    FILE *f = fopen(path, "rb");
    if (!f || fseek(f, 0, SEEK_END)) return 1;
    long total = ftell(f) / (long)sizeof(double);
    rewind(f);
    double *data = malloc(sizeof(double) * total);
    if (!data || fread(data, sizeof(double), total, f) != (size_t)total) return 1;
    fclose(f);
    memset(e, 0, sizeof *e);
    e->w = malloc(sizeof(casadi_real) * (HZ_SZ_W + 1));
    e->P = data + HZ_N;
    *z = data;
    *nz = *nout = HZ_N;
    return total <= HZ_N;
}

static int evaluate(evaluator *e, const double *z, double *dz) { return hz_field(e, z, dz); }
#else
typedef struct {
    const casadi_real **arg;
    casadi_real **res;
    casadi_int *iw;
    casadi_real *w;
} evaluator;

static int setup(evaluator *e, const char *path, double **z, long *nz, long *nout) {
    *nz = numel(hz_loop_field_sparsity_in(0));
    long nP = numel(hz_loop_field_sparsity_in(1));
    *nout = numel(hz_loop_field_sparsity_out(0));
    double *data = malloc(sizeof(double) * (*nz + nP));
    FILE *f = fopen(path, "rb");
    if (!f || !data || fread(data, sizeof(double), *nz + nP, f) != (size_t)(*nz + nP)) return 1;
    fclose(f);
    casadi_int sz_arg, sz_res, sz_iw, sz_w;
    hz_loop_field_work(&sz_arg, &sz_res, &sz_iw, &sz_w);
    e->arg = malloc(sizeof(casadi_real *) * (sz_arg > 2 ? sz_arg : 2));
    e->res = malloc(sizeof(casadi_real *) * (sz_res > 1 ? sz_res : 1));
    e->iw = malloc(sizeof(casadi_int) * (sz_iw + 1));
    e->w = malloc(sizeof(casadi_real) * (sz_w + 1));
    e->arg[1] = data + *nz;
    *z = data;
    return 0;
}

static int evaluate(evaluator *e, const double *z, double *dz) {
    e->arg[0] = z;
    e->res[0] = dz;
    return hz_loop_field(e->arg, e->res, e->iw, e->w, 0);
}
#endif

int main(int argc, char **argv) {
    if (argc != 4) {
        fprintf(stderr, "usage: timing_field INPUT_FILE N_EVALUATIONS REPETITIONS\n");
        return 1;
    }
    long n_eval = atol(argv[2]), reps = atol(argv[3]);
    evaluator e;
    double *z;
    long nz, nout;
    if (setup(&e, argv[1], &z, &nz, &nout)) {
        fprintf(stderr, "timing_field: cannot read %s\n", argv[1]);
        return 1;
    }
    double *dz = malloc(sizeof(double) * nout), *first = malloc(sizeof(double) * nout);
    if (evaluate(&e, z, dz)) return 1;
    for (long i = 0; i < nout; ++i) first[i] = dz[i];
    double best = 1e300;
    for (long r = 0; r < reps; ++r) {
        double t0 = now();
        for (long k = 0; k < n_eval; ++k) {
            z[0] += 1e-300 * dz[0];
            evaluate(&e, z, dz);
        }
        double t = now() - t0;
        if (t < best) best = t;
    }
    printf("{\"ns_per_evaluation\": %.3f, \"output\": [", 1e9 * best / n_eval);
    for (long i = 0; i < nout; ++i) printf("%s%.17g", i ? ", " : "", first[i]);
    printf("]}\n");
    return 0;
}
