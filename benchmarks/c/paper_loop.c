/* A plain C reference for adaptarm's sampled paper loop (benchmarks/run.py builds and runs it).

   The paper's two-link arm (Section 4, Eq. 25, Table 1: true P, A = diag(0.6, 0.6)), the cubic
   reference of Eq. (27) from q0 = [0, 0] to qf = [1, 2] rad in tf = 1 s, the first-order filter
   H(s) = 1/(s + lambda), lambda = 5 (r = e' + lambda e, q_r' = q_d' + lambda e,
   q_r'' = q_d'' + lambda e', Eqs. 1-3), and the adaptive law of Eqs. (17), (18), (23) with
   diagonal K = 20 I, Ki = 40 I, Gamma = 0.5 I, A_hat = I, P_hat(0) of Eq. (28): the gains of
   adaptarm's paper scenario (src/adaptarm/scenarios/paper.toml).

   Sampled-data semantics of adaptarm.simulation.sampled.simulate_sampled: at t_k = k h
   (h = 1 ms) the controller computes tau_k and its state derivative, updates its state by
   forward Euler, and the plant of Eq. (4) is integrated over [t_k, t_k + h] by `substeps`
   classical RK4 steps with tau_k held. The output grid (every sample: t, q, q', tau, P_hat, e,
   r and V of Eq. A1) and the run metrics (RMS, max and final |e|, max |tau|, V(0), V(T), the
   largest rise of V) are recorded as adaptarm records them. The arithmetic follows adaptarm's
   compiled kernels operation by operation, so the two agree to rounding.

   Usage: paper_loop [substeps=1] [repeats=21] [grid.bin]
   Prints the median and the least wall time of one whole run (clock_gettime, CLOCK_MONOTONIC)
   over `repeats` runs, then the final state and the metrics; with a third argument, writes the
   output grid as raw doubles, row by row: t, q (2), qd (2), tau (2), P_hat (8).
   Built as a shared library (cc -O2 -shared -fPIC), paper_loop_time(substeps) times one run
   for a caller in the same process. */

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define N 2
#define P 8

static const double P_TRUE[P] = {1.66, 0.42, 0.63, 3.75, 1.25, 0.42, 0.63, 1.25};
static const double P_HAT0[P] = {2.0, 1.0, 0.5, 3.0, 1.6, 1.0, 0.5, 1.6};
static const double A_TRUE[N] = {0.6, 0.6};
static const double A_HAT_INV[N] = {1.0, 1.0};
static const double K[N] = {20.0, 20.0};
static const double KI[N] = {40.0, 40.0};
static const double GAMMA = 0.5;
static const double LAMBDA = 5.0;
static const double Q0[N] = {0.0, 0.0};
static const double QF[N] = {1.0, 2.0};
static const double TF = 1.0;
static const double RATE_HZ = 1000.0;
static const double DURATION = 5.0;

typedef struct {
    double *t, *q, *qd, *tau, *P_hat, *e, *r, *V;
    double metrics[4 * N + 3];
    double q_end[N], qd_end[N], z_end[N], P_hat_end[P];
} Run;

/* Eq. (27): q_d, q_d', q_d'' at t (held at qf after tf). */
static void cubic(double t, double *q_d, double *qd_d, double *qdd_d) {
    double u = fmin(fmax(t / TF, 0.0), 1.0);
    double s = 3.0 * u * u - 2.0 * u * u * u;
    double sd = (6.0 * u - 6.0 * u * u) / TF;
    double sdd = t >= TF ? 0.0 : (6.0 - 12.0 * u) / (TF * TF);
    for (int i = 0; i < N; i++) {
        double dq = QF[i] - Q0[i];
        q_d[i] = Q0[i] + s * dq;
        qd_d[i] = sd * dq;
        qdd_d[i] = sdd * dq;
    }
}

/* D(q) of Eq. (25). */
static void mass_matrix(const double *q, const double *Pv, double D[N][N]) {
    double c2 = cos(q[1]);
    D[0][0] = Pv[0] + 2.0 * Pv[2] * c2;
    D[0][1] = Pv[1] + Pv[2] * c2;
    D[1][0] = Pv[5] + Pv[6] * c2;
    D[1][1] = Pv[5];
}

/* q'' = D^-1 (A tau - C q' - G), Eq. (4); returns 0 if D is not positive definite. */
static int plant(const double *q, const double *qd, const double *tau, double *qdd) {
    double D[N][N], Cm[N][N], G[N], rhs[N];
    mass_matrix(q, P_TRUE, D);
    double s2 = sin(q[1]);
    Cm[0][0] = -P_TRUE[2] * qd[1] * s2;
    Cm[0][1] = -P_TRUE[2] * (qd[0] + qd[1]) * s2;
    Cm[1][0] = P_TRUE[6] * qd[0] * s2;
    Cm[1][1] = 0.0;
    double c1 = cos(q[0]), c12 = cos(q[0] + q[1]);
    G[0] = P_TRUE[3] * c1 + P_TRUE[4] * c12;
    G[1] = P_TRUE[7] * c12;
    for (int i = 0; i < N; i++) {
        double acc = 0.0;
        for (int j = 0; j < N; j++) acc += Cm[i][j] * qd[j];
        rhs[i] = A_TRUE[i] * tau[i] - (acc + G[i]);
    }
    double a = D[0][0];
    double det = a * D[1][1] - D[0][1] * D[1][0];
    if (!(a > 0.0 && det > 0.0)) return 0;
    double inv = 1.0 / det;
    qdd[0] = (D[1][1] * rhs[0] - D[0][1] * rhs[1]) * inv;
    qdd[1] = (a * rhs[1] - D[1][0] * rhs[0]) * inv;
    return 1;
}

/* `substeps` classical RK4 steps from a to b with tau held, in place on (q, qd). */
static int rk4_hold(double *q, double *qd, const double *tau, double a, double b, int substeps) {
    double dt = (b - a) / substeps, a1[N], a2[N], a3[N], a4[N], qs[N], vs[N];
    int ok = 1;
    for (int s = 0; s < substeps; s++) {
        ok &= plant(q, qd, tau, a1);
        for (int i = 0; i < N; i++) {
            qs[i] = q[i] + 0.5 * dt * qd[i];
            vs[i] = qd[i] + 0.5 * dt * a1[i];
        }
        ok &= plant(qs, vs, tau, a2);
        for (int i = 0; i < N; i++) {
            qs[i] = q[i] + 0.5 * dt * (qd[i] + 0.5 * dt * a1[i]);
            vs[i] = qd[i] + 0.5 * dt * a2[i];
        }
        ok &= plant(qs, vs, tau, a3);
        for (int i = 0; i < N; i++) {
            qs[i] = q[i] + dt * (qd[i] + 0.5 * dt * a2[i]);
            vs[i] = qd[i] + dt * a3[i];
        }
        ok &= plant(qs, vs, tau, a4);
        for (int i = 0; i < N; i++) {
            double v1 = qd[i], v2 = qd[i] + 0.5 * dt * a1[i], v3 = qd[i] + 0.5 * dt * a2[i];
            double v4 = qd[i] + dt * a3[i];
            q[i] = q[i] + (dt / 6.0) * (v1 + 2.0 * v2 + 2.0 * v3 + v4);
            qd[i] = qd[i] + (dt / 6.0) * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i]);
        }
    }
    return ok;
}

/* V of Eq. (A1): 1/2 (r^T D r + z^T A A_hat^-1 Ki z + eta^T Q^-1 eta), eta = P - M P_hat,
   Q = M(A A_hat^-1) Gamma (all diagonal here but D). */
static double lyapunov(const double *q, const double *r, const double *z, const double *P_hat) {
    double D[N][N];
    mass_matrix(q, P_TRUE, D);
    double v = 0.0, w = 0.0, u = 0.0;
    for (int i = 0; i < N; i++) {
        double acc = 0.0;
        for (int j = 0; j < N; j++) acc += D[i][j] * r[j];
        v += r[i] * acc;
    }
    for (int i = 0; i < N; i++) w += z[i] * (A_TRUE[i] * A_HAT_INV[i] * KI[i] * z[i]);
    for (int j = 0; j < P; j++) {
        int row = j < 5 ? 0 : 1;
        double ml = A_TRUE[row] * A_HAT_INV[row];
        double eta = P_TRUE[j] - ml * P_hat[j];
        u += eta * ((1.0 / (ml * GAMMA)) * eta);
    }
    return 0.5 * (v + w + u);
}

/* One run; returns the number of samples completed (n_samples + 1 on success). */
static long run(Run *out, int substeps) {
    const double h = 1.0 / RATE_HZ;
    const long n_samples = lround(DURATION * RATE_HZ);
    double q[N], qd[N], z[N], P_hat[P];
    double q_d[N], qd_d[N], qdd_d[N], e[N], ed[N], r[N], qr_d[N], qr_dd[N], tau[N];
    double Psi[N][P], dz[N], dP_hat[P];
    double *m = out->metrics, V_prev = 0.0, rise = 0.0;
    cubic(0.0, q_d, qd_d, qdd_d);
    for (int i = 0; i < N; i++) {
        q[i] = q_d[i];
        qd[i] = 0.0;
        z[i] = 0.0;
    }
    for (int j = 0; j < P; j++) P_hat[j] = P_HAT0[j];
    for (int i = 0; i < 4 * N + 3; i++) m[i] = 0.0;
    long k;
    for (k = 0; k <= n_samples; k++) {
        double t_k = k * h;
        cubic(t_k, q_d, qd_d, qdd_d);
        /* Eqs. (1)-(3) */
        for (int i = 0; i < N; i++) {
            e[i] = q_d[i] - q[i];
            ed[i] = qd_d[i] - qd[i];
            r[i] = ed[i] + LAMBDA * e[i];
            qr_d[i] = qd_d[i] + LAMBDA * e[i];
            qr_dd[i] = qdd_d[i] + LAMBDA * ed[i];
        }
        /* Psi of Eqs. (5)-(7) for the two-link arm */
        double c1 = cos(q[0]), c2 = cos(q[1]), s2 = sin(q[1]), c12 = cos(q[0] + q[1]);
        double b1 = qr_dd[0], b2 = qr_dd[1];
        Psi[0][0] = b1;
        Psi[0][1] = b2;
        Psi[0][2] = (2.0 * b1 + b2) * c2 - (qd[1] * qr_d[0] + (qd[0] + qd[1]) * qr_d[1]) * s2;
        Psi[0][3] = c1;
        Psi[0][4] = c12;
        Psi[0][5] = Psi[0][6] = Psi[0][7] = 0.0;
        Psi[1][0] = Psi[1][1] = Psi[1][2] = Psi[1][3] = Psi[1][4] = 0.0;
        Psi[1][5] = b1 + b2;
        Psi[1][6] = b1 * c2 + qd[0] * qr_d[0] * s2;
        Psi[1][7] = c12;
        /* Eqs. (17), (18), (23) */
        for (int i = 0; i < N; i++) {
            double s_psi = 0.0;
            for (int j = 0; j < P; j++) s_psi += Psi[i][j] * P_hat[j];
            tau[i] = A_HAT_INV[i] * (s_psi + K[i] * r[i] + KI[i] * z[i]);
            dz[i] = r[i];
        }
        for (int j = 0; j < P; j++) {
            double acc = 0.0;
            for (int i = 0; i < N; i++) acc += Psi[i][j] * r[i];
            dP_hat[j] = GAMMA * acc;
        }
        /* the output grid (every sample) and the metrics */
        double v = lyapunov(q, r, z, P_hat);
        for (int i = 0; i < N; i++) {
            m[i] += e[i] * e[i];
            m[N + i] = fmax(m[N + i], fabs(e[i]));
            m[2 * N + i] = fabs(e[i]);
            m[3 * N + i] = fmax(m[3 * N + i], fabs(tau[i]));
        }
        if (k == 0) m[4 * N] = v;
        else rise = fmax(rise, v - V_prev);
        V_prev = v;
        out->t[k] = t_k;
        for (int i = 0; i < N; i++) {
            out->q[N * k + i] = q[i];
            out->qd[N * k + i] = qd[i];
            out->tau[N * k + i] = tau[i];
            out->e[N * k + i] = e[i];
            out->r[N * k + i] = r[i];
        }
        for (int j = 0; j < P; j++) out->P_hat[P * k + j] = P_hat[j];
        out->V[k] = v;
        if (k == n_samples) break;
        /* forward Euler, then the plant over [t_k, t_k + h] with tau held */
        for (int i = 0; i < N; i++) z[i] = z[i] + h * dz[i];
        for (int j = 0; j < P; j++) P_hat[j] = P_hat[j] + h * dP_hat[j];
        int ok = rk4_hold(q, qd, tau, t_k, t_k + h, substeps);
        int finite = 1;
        for (int i = 0; i < N; i++) finite &= isfinite(q[i]) && isfinite(qd[i]) && isfinite(z[i]);
        for (int j = 0; j < P; j++) finite &= isfinite(P_hat[j]);
        if (!finite || !ok) return k + 1;
    }
    for (int i = 0; i < N; i++) m[i] = sqrt(m[i] / (double)(n_samples + 1));
    m[4 * N + 1] = V_prev;
    m[4 * N + 2] = rise;
    for (int i = 0; i < N; i++) {
        out->q_end[i] = q[i];
        out->qd_end[i] = qd[i];
        out->z_end[i] = z[i];
    }
    for (int j = 0; j < P; j++) out->P_hat_end[j] = P_hat[j];
    return n_samples + 1;
}

/* The output buffers of a run of n_out samples; 0 if out of memory. */
static int alloc_run(Run *out, long n_out) {
    out->t = malloc(n_out * sizeof(double));
    out->q = malloc(n_out * N * sizeof(double));
    out->qd = malloc(n_out * N * sizeof(double));
    out->tau = malloc(n_out * N * sizeof(double));
    out->P_hat = malloc(n_out * P * sizeof(double));
    out->e = malloc(n_out * N * sizeof(double));
    out->r = malloc(n_out * N * sizeof(double));
    out->V = malloc(n_out * sizeof(double));
    return out->t && out->q && out->qd && out->tau && out->P_hat && out->e && out->r && out->V;
}

/* For a caller in the same process (benchmarks/run.py loads this file built as a shared
   library and times rounds of this loop beside rounds of adaptarm's): the wall time (s) of
   one whole run with `substeps`, its buffers allocated on the first call; negative if it
   fails. */
double paper_loop_time(int substeps) {
    static Run out;
    static long n_out = 0;
    if (n_out == 0) {
        long n = lround(DURATION * RATE_HZ) + 1;
        if (!alloc_run(&out, n)) return -1.0;
        n_out = n;
    }
    if (substeps < 1) return -1.0;
    struct timespec a, b;
    clock_gettime(CLOCK_MONOTONIC, &a);
    long k = run(&out, substeps);
    clock_gettime(CLOCK_MONOTONIC, &b);
    if (k != n_out) return -1.0;
    return (b.tv_sec - a.tv_sec) + 1e-9 * (b.tv_nsec - a.tv_nsec);
}

static int cmp(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static void print_vec(const char *name, const double *v, int n) {
    printf("%s", name);
    for (int i = 0; i < n; i++) printf(" %.17g", v[i]);
    printf("\n");
}

int main(int argc, char **argv) {
    int substeps = argc > 1 ? atoi(argv[1]) : 1;
    int repeats = argc > 2 ? atoi(argv[2]) : 21;
    if (substeps < 1 || repeats < 1) {
        fprintf(stderr, "paper_loop: substeps and repeats must be positive integers\n");
        return 2;
    }
    long n_out = lround(DURATION * RATE_HZ) + 1;
    Run out;
    int ok = alloc_run(&out, n_out);
    double *times = malloc(repeats * sizeof(double));
    if (!ok || !times) {
        fprintf(stderr, "paper_loop: out of memory\n");
        return 1;
    }
    if (run(&out, substeps) != n_out) { /* warm-up run, and the divergence check */
        fprintf(stderr, "paper_loop: the closed loop diverged\n");
        return 1;
    }
    for (int rep = 0; rep < repeats; rep++) {
        struct timespec a, b;
        clock_gettime(CLOCK_MONOTONIC, &a);
        run(&out, substeps);
        clock_gettime(CLOCK_MONOTONIC, &b);
        times[rep] = (b.tv_sec - a.tv_sec) + 1e-9 * (b.tv_nsec - a.tv_nsec);
    }
    qsort(times, repeats, sizeof(double), cmp);
    double median = repeats % 2 ? times[repeats / 2]
                                : 0.5 * (times[repeats / 2 - 1] + times[repeats / 2]);
    printf("time_s %.9g\n", median);
    printf("time_min_s %.9g\n", times[0]);
    printf("substeps %d\nsamples %ld\n", substeps, n_out);
    print_vec("q", out.q_end, N);
    print_vec("qd", out.qd_end, N);
    print_vec("z", out.z_end, N);
    print_vec("P_hat", out.P_hat_end, P);
    print_vec("tau", out.tau + N * (n_out - 1), N);
    print_vec("metrics", out.metrics, 4 * N + 3);
    if (argc > 3) {
        FILE *f = fopen(argv[3], "wb");
        if (!f) {
            fprintf(stderr, "paper_loop: cannot write %s\n", argv[3]);
            return 1;
        }
        for (long k = 0; k < n_out; k++) {
            fwrite(out.t + k, sizeof(double), 1, f);
            fwrite(out.q + N * k, sizeof(double), N, f);
            fwrite(out.qd + N * k, sizeof(double), N, f);
            fwrite(out.tau + N * k, sizeof(double), N, f);
            fwrite(out.P_hat + P * k, sizeof(double), P, f);
        }
        fclose(f);
    }
    return 0;
}
