/*
 * Reference for benchmarks/bench_c_limit.py: a plain C Dormand-Prince 5(4) for the 7-state
 * rigid-body attitude problem x = [q_BN (4, scalar last), omega_B (3)], with the same step
 * control as scipy's RK45 (safety 0.9, factors in [0.2, 10], no growth right after a
 * rejection, RMS error norm scaled by atol + rtol max(|y|, |y_new|)), the same initial step
 * selection and the same quartic dense output (Shampine's P matrix) sampled at given times.
 * Written independently of propagation/rk45.py (the numba kernel) so that the benchmark
 * measures what a compiled C implementation of the same algorithm costs.
 *
 * Build: cc -O3 -shared -fPIC -o libdopri5_rigid.so dopri5_rigid.c -lm
 * Entry: int dopri5_rigid(const double *t_eval, long n_out, const double *y0,
 *                         const double *inertia, const double *inv_inertia,
 *                         const double *torque, double rtol, double atol,
 *                         double *out, long *counters)
 * returns 0 on success, 1 if the step size underflowed; counters = {steps, rejected, fev}.
 */
#include <math.h>

#define N 7

static const double A[6][5] = {
    {0, 0, 0, 0, 0},
    {1.0 / 5, 0, 0, 0, 0},
    {3.0 / 40, 9.0 / 40, 0, 0, 0},
    {44.0 / 45, -56.0 / 15, 32.0 / 9, 0, 0},
    {19372.0 / 6561, -25360.0 / 2187, 64448.0 / 6561, -212.0 / 729, 0},
    {9017.0 / 3168, -355.0 / 33, 46732.0 / 5247, 49.0 / 176, -5103.0 / 18656},
};
static const double B[6] = {35.0 / 384, 0, 500.0 / 1113, 125.0 / 192, -2187.0 / 6784,
                            11.0 / 84};
static const double E[7] = {-71.0 / 57600, 0, 71.0 / 16695, -71.0 / 1920,
                            17253.0 / 339200, -22.0 / 525, 1.0 / 40};
static const double P[7][4] = {
    {1, -8048581381.0 / 2820520608, 8663915743.0 / 2820520608, -12715105075.0 / 11282082432},
    {0, 0, 0, 0},
    {0, 131558114200.0 / 32700410799, -68118460800.0 / 10900136933,
     87487479700.0 / 32700410799},
    {0, -1754552775.0 / 470086768, 14199869525.0 / 1410260304, -10690763975.0 / 1880347072},
    {0, 127303824393.0 / 49829197408, -318862633887.0 / 49829197408,
     701980252875.0 / 199316789632},
    {0, -282668133.0 / 205662961, 2019193451.0 / 616988883, -1453857185.0 / 822651844},
    {0, 40617522.0 / 29380423, -110615467.0 / 29380423, 69997945.0 / 29380423},
};

static void rhs(const double *y, const double *J, const double *Ji, const double *M,
                double *f) {
    double qx = y[0], qy = y[1], qz = y[2], qw = y[3], wx = y[4], wy = y[5], wz = y[6];
    f[0] = 0.5 * (qw * wx + qy * wz - qz * wy);
    f[1] = 0.5 * (qw * wy + qz * wx - qx * wz);
    f[2] = 0.5 * (qw * wz + qx * wy - qy * wx);
    f[3] = -0.5 * (qx * wx + qy * wy + qz * wz);
    double hx = J[0] * wx + J[1] * wy + J[2] * wz;
    double hy = J[3] * wx + J[4] * wy + J[5] * wz;
    double hz = J[6] * wx + J[7] * wy + J[8] * wz;
    double rx = M[0] - (wy * hz - wz * hy);
    double ry = M[1] - (wz * hx - wx * hz);
    double rz = M[2] - (wx * hy - wy * hx);
    f[4] = Ji[0] * rx + Ji[1] * ry + Ji[2] * rz;
    f[5] = Ji[3] * rx + Ji[4] * ry + Ji[5] * rz;
    f[6] = Ji[6] * rx + Ji[7] * ry + Ji[8] * rz;
}

static double rms(const double *x) {
    double s = 0.0;
    for (int i = 0; i < N; i++) s += x[i] * x[i];
    return sqrt(s / N);
}

static double initial_step(double t0, const double *y0, const double *f0, double t_bound,
                           double rtol, double atol, const double *J, const double *Ji,
                           const double *M) {
    double tmp[N], y1[N], f1[N];
    double interval = fabs(t_bound - t0);
    for (int i = 0; i < N; i++) tmp[i] = y0[i] / (atol + fabs(y0[i]) * rtol);
    double d0 = rms(tmp);
    for (int i = 0; i < N; i++) tmp[i] = f0[i] / (atol + fabs(y0[i]) * rtol);
    double d1 = rms(tmp);
    double h0 = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
    if (h0 > interval) h0 = interval;
    for (int i = 0; i < N; i++) y1[i] = y0[i] + h0 * f0[i];
    rhs(y1, J, Ji, M, f1);
    for (int i = 0; i < N; i++) tmp[i] = (f1[i] - f0[i]) / (atol + fabs(y0[i]) * rtol);
    double d2 = rms(tmp) / h0;
    double h1 = (d1 <= 1e-15 && d2 <= 1e-15) ? fmax(1e-6, h0 * 1e-3)
                                             : pow(0.01 / fmax(d1, d2), 0.2);
    return fmin(fmin(100.0 * h0, h1), interval);
}

int dopri5_rigid(const double *t_eval, long n_out, const double *y0, const double *J,
                 const double *Ji, const double *M, double rtol, double atol, double *out,
                 long *counters) {
    double y[N], y_new[N], ys[N], f[N], k[7][N], err[N];
    double t = t_eval[0], t_bound = t_eval[n_out - 1];
    for (int i = 0; i < N; i++) y[i] = y0[i];
    rhs(y, J, Ji, M, f);
    long fev = 2, steps = 0, rejected = 0, i_out = 0;
    double h_abs = initial_step(t, y, f, t_bound, rtol, atol, J, Ji, M);
    for (;;) {
        double min_step = 10.0 * fabs(nextafter(t, INFINITY) - t);
        if (h_abs < min_step) h_abs = min_step;
        int was_rejected = 0;
        double h, t_new;
        for (;;) {
            if (h_abs < min_step) {
                counters[0] = steps; counters[1] = rejected; counters[2] = fev;
                return 1;
            }
            t_new = t + h_abs;
            if (t_new > t_bound) t_new = t_bound;
            h = t_new - t;
            h_abs = fabs(h);
            for (int j = 0; j < N; j++) k[0][j] = f[j];
            for (int s = 1; s < 6; s++) {
                for (int j = 0; j < N; j++) {
                    double acc = 0.0;
                    for (int m = 0; m < s; m++) acc += k[m][j] * A[s][m];
                    ys[j] = y[j] + acc * h;
                }
                rhs(ys, J, Ji, M, k[s]);
            }
            for (int j = 0; j < N; j++) {
                double acc = 0.0;
                for (int m = 0; m < 6; m++) acc += k[m][j] * B[m];
                y_new[j] = y[j] + h * acc;
            }
            rhs(y_new, J, Ji, M, k[6]);
            fev += 6;
            for (int j = 0; j < N; j++) {
                double acc = 0.0;
                for (int m = 0; m < 7; m++) acc += k[m][j] * E[m];
                err[j] = acc * h / (atol + fmax(fabs(y[j]), fabs(y_new[j])) * rtol);
            }
            double en = rms(err);
            if (en < 1.0) {
                double factor = en == 0.0 ? 10.0 : fmin(10.0, 0.9 * pow(en, -0.2));
                if (was_rejected && factor > 1.0) factor = 1.0;
                h_abs *= factor;
                break;
            }
            h_abs *= isfinite(en) ? fmax(0.2, 0.9 * pow(en, -0.2)) : 0.2;
            was_rejected = 1;
            rejected++;
        }
        steps++;
        if (i_out < n_out && t_eval[i_out] <= t_new) {
            double Q[N][4];
            for (int j = 0; j < N; j++)
                for (int c = 0; c < 4; c++) {
                    double acc = 0.0;
                    for (int m = 0; m < 7; m++) acc += k[m][j] * P[m][c];
                    Q[j][c] = acc;
                }
            while (i_out < n_out && t_eval[i_out] <= t_new) {
                double x = (t_eval[i_out] - t) / h, x2 = x * x, x3 = x2 * x, x4 = x3 * x;
                double *row = out + i_out * N;
                for (int j = 0; j < N; j++)
                    row[j] = h * (Q[j][0] * x + Q[j][1] * x2 + Q[j][2] * x3 + Q[j][3] * x4) +
                             y[j];
                i_out++;
            }
        }
        t = t_new;
        for (int j = 0; j < N; j++) { y[j] = y_new[j]; f[j] = k[6][j]; }
        if (t >= t_bound) break;
    }
    counters[0] = steps; counters[1] = rejected; counters[2] = fev;
    return 0;
}
