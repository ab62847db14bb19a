/* How far two threads scale on this machine with no memory at all: loops
 * that touch nothing but registers, one thread against two (each doing the
 * same work), the median of 11 alternating pairs, as tools/bench/bench.py takes
 * its scaling. "ilp": 8 independent multiply chains (limited by the core's
 * throughput, as the traversal's coherent camera rays are); "dep": one
 * chain (limited by latency). Two cores of their own would give 2.0 for
 * both; two vCPUs that share a physical core, or a host that slows a core
 * when both run, would give less, and most for "ilp" (docs/benchmarks.md
 * gives this machine's figures). Not part of the build:
 *
 *     cc -O2 -pthread tools/bench/cpu_ceiling.c -o /tmp/cpu_ceiling && /tmp/cpu_ceiling
 */
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define STEPS 60000000L
#define PAIRS 11

static volatile double sink;

static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static void *ilp(void *arg) {
    (void)arg;
    double x0 = 1, x1 = 1, x2 = 1, x3 = 1, x4 = 1, x5 = 1, x6 = 1, x7 = 1;
    const double m = 1.0000001;
    for (long i = 0; i < STEPS; i++) {
        x0 *= m; x1 *= m; x2 *= m; x3 *= m; x4 *= m; x5 *= m; x6 *= m; x7 *= m;
    }
    sink = x0 + x1 + x2 + x3 + x4 + x5 + x6 + x7;
    return NULL;
}

static void *dep(void *arg) {
    (void)arg;
    double x = 1;
    const double m = 1.0000001;
    for (long i = 0; i < 2 * STEPS; i++) x *= m;
    sink = x;
    return NULL;
}

static int by_value(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static void scaling(const char *name, void *(*work)(void *)) {
    double r[PAIRS];
    work(NULL);  /* warm-up: the clock's ramp */
    for (int p = 0; p < PAIRS; p++) {
        double t0 = now();
        work(NULL);
        double one = now() - t0;
        pthread_t a, b;
        t0 = now();
        if (pthread_create(&a, NULL, work, NULL) || pthread_create(&b, NULL, work, NULL)) {
            fprintf(stderr, "cpu_ceiling: no threads\n");
            exit(1);
        }
        pthread_join(a, NULL);
        pthread_join(b, NULL);
        r[p] = 2.0 * one / (now() - t0);
    }
    qsort(r, PAIRS, sizeof(r[0]), by_value);
    printf("%-4s two threads / one: median %.3f (pairs %.3f-%.3f)\n", name, r[PAIRS / 2], r[0], r[PAIRS - 1]);
}

int main(void) {
    for (int round = 0; round < 2; round++) {
        scaling("ilp", ilp);
        scaling("dep", dep);
    }
    return 0;
}
