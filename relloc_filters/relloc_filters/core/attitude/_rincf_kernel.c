/*
 * Compiled step of relloc_filters.core.attitude.rincf_fast.RincfFast (thesis §4.3.5 RINCF,
 * §4.4.4 selective update, the RincfExtensions of rincf.py; fixed magnetometer gates or the
 * adaptive MagDisturbance detector). P is written only when MagDisturbance adopts a new field.
 *
 * The same equations, written in the same order as RincfFast._step_py (the Python
 * fallback, which documents them line by line); built with -ffp-contract=off so that
 * no multiply-add is fused and both give the same floating-point result. The test suite
 * checks this kernel against the Python step and the numpy reference Rincf (1e-9 rad).
 *
 * State S (float64, S_LEN) and parameters P (float64, P_LEN): layouts of rincf_fast.py
 * (S_* and P_* there; the module reports S_LEN and P_LEN so that a mismatch is caught).
 *
 *   step(S, P, dt, g, a, m, compensated) -> flags
 *       g, a: 3-sequences of floats (gyro [rad/s], specific force [m/s²], body frame);
 *       m: 3-sequence or None (no magnetometer); compensated: the accelerometer sample
 *       had the platform acceleration removed (bypasses the strapdown low-pass).
 *       Returns 0 (no magnetometer), 1 (magnetometer used), 2 (magnetometer disturbed).
 *
 *   run(S, P, t, g, a, m, max_dt, t_prev, q_out, b_out, flags_out[, hgain_out])
 *       -> (rejected, t_last)
 *       the batch loop of RincfFast.run over C-contiguous float64 arrays t (N,), g, a
 *       (N, 3), m (N, 3) or None (a row that is not finite: no magnetometer for that
 *       sample), outputs q_out (N, 4), b_out (N, 3), flags_out (N,) uint8 and, when
 *       given (not None), hgain_out (N,) float64: S[S_HGAIN] after each sample (the
 *       heading-gain factor the covariance propagation needs); the checks of
 *       RincfFast.update (a rejected sample repeats the last state); the filter must be
 *       initialised (t_prev: its last accepted stamp). Module constant RUN_HGAIN = 1.
 *
 *   cov_propagate(...): one propagation of covariance.RincfCovariance (below).
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

enum { S_Q = 0, S_QI = 4, S_QD = 8, S_B = 12, S_AI = 15, S_WLP = 18, S_ALP = 21, S_REST = 24,
       S_NREF = 25, S_DREF = 26, S_NCAND = 27, S_DCAND = 28, S_CTIME = 29, S_CROT = 30,
       S_DTIME = 31, S_RECOV = 32, S_TINIT = 33, S_HGAIN = 34, S_NEWF = 35, S_LEN = 36 };
enum {
    P_KA = 0, P_KACC = 12, P_KB = 24, P_KB_HEADING_ONLY = 42, P_BE_C = 43, P_BE_S = 44,
    P_DT_NOM = 45, P_LOWPASS = 46, P_TAU = 47, P_ACC_GATE_ON = 48, P_ACC_GATE = 49,
    P_ACC_NORM_REF = 50, P_NORM_GATE_ON = 51, P_NORM_TOL = 52, P_NORM_REF = 53,
    P_DIP_GATE_ON = 54, P_DIP_TOL = 55, P_DIP_REF = 56, P_SELECTIVE = 57, P_REST_BIAS = 58,
    P_REST_GYRO_MAX2 = 59, P_REST_GYRO_TOL2 = 60, P_REST_ACC_TOL2 = 61, P_REST_TIME = 62,
    P_REST_LP_TAU = 63, P_REST_BIAS_TAU = 64,
    P_MD_ON = 65, P_MD_NORM_TOL = 66, P_MD_DIP_TOL = 67, P_MD_REF_TAU = 68, P_MD_REF_BAND = 69,
    P_MD_CAND_TAU = 70, P_MD_NF_TIME = 71, P_MD_NF_ROT = 72, P_MD_REC_TIME = 73,
    P_MD_REC_GAIN = 74, P_MD_RATE_MAX = 75, P_MD_START = 76, P_TAU_H = 77, P_LEN = 78
};

/* MagDisturbance bookkeeping of a disturbed sample (rincf_fast._mag_disturbed_step) */
static void mag_disturbed_step(double *S, double *P, double m_norm, double dip, double dt,
                               double rot)
{
    S[S_DTIME] += dt;
    S[S_RECOV] = 0.0;
    double n_c = S[S_NCAND], d_c = S[S_DCAND];
    if (fabs(m_norm - n_c) <= P[P_MD_NORM_TOL] * n_c && fabs(dip - d_c) <= P[P_MD_DIP_TOL]) {
        S[S_CTIME] += dt;
        S[S_CROT] += rot;
    } else {
        S[S_CTIME] = 0.0;
        S[S_CROT] = 0.0;
    }
    double k = dt / P[P_MD_CAND_TAU];
    if (k > 1.0)
        k = 1.0;
    S[S_NCAND] = n_c + k * (m_norm - n_c);
    S[S_DCAND] = d_c + k * (dip - d_c);
    if (S[S_CTIME] >= P[P_MD_NF_TIME] && S[S_CROT] >= P[P_MD_NF_ROT]) {
        S[S_NREF] = S[S_NCAND];
        S[S_DREF] = S[S_DCAND];
        P[P_BE_C] = cos(S[S_DREF]);
        P[P_BE_S] = sin(S[S_DREF]);
        S[S_CTIME] = 0.0;
        S[S_CROT] = 0.0;
        S[S_NEWF] += 1.0;
    }
}

/* heading-gain factor after a disturbance / at start-up (rincf_fast._mag_recovery) */
static double mag_recovery(double *S, const double *P, double dt)
{
    if (S[S_DTIME] > 0.0) {
        S[S_RECOV] = P[P_MD_REC_TIME];
        S[S_DTIME] = 0.0;
        S[S_NCAND] = S[S_NREF];
        S[S_DCAND] = S[S_DREF];
        S[S_CTIME] = 0.0;
        S[S_CROT] = 0.0;
    }
    double boost = 1.0;
    if (S[S_RECOV] > 0.0) {
        S[S_RECOV] -= dt;
        boost = P[P_MD_REC_GAIN];
    }
    if (P[P_MD_START] != 0.0 && S[S_TINIT] < P[P_TAU_H]) {
        double v = P[P_TAU_H] / S[S_TINIT];
        if (v > boost)
            boost = v;
    }
    return boost;
}

/* exp(φ) as rincf_fast._exp */
static void quat_exp(double p0, double p1, double p2, double *e)
{
    double ang = sqrt(p0 * p0 + p1 * p1 + p2 * p2);
    if (ang < 1e-12) {
        double ew = 1.0, ex = 0.5 * p0, ey = 0.5 * p1, ez = 0.5 * p2;
        double n = sqrt(ew * ew + ex * ex + ey * ey + ez * ez);
        e[0] = ew / n; e[1] = ex / n; e[2] = ey / n; e[3] = ez / n;
        return;
    }
    double s = sin(0.5 * ang) / ang;
    e[0] = cos(0.5 * ang); e[1] = s * p0; e[2] = s * p1; e[3] = s * p2;
}

static int rincf_step(double *S, double *P, double dt, const double *g, const double *a,
                      const double *m, int compensated)
{
    double bx = S[S_B], by = S[S_B + 1], bz = S[S_B + 2];
    double gx = g[0], gy = g[1], gz = g[2];
    /* prediction, eq. 4.15 */
    double ox = (gx - bx) * dt, oy = (gy - by) * dt, oz = (gz - bz) * dt;
    double ang = sqrt(ox * ox + oy * oy + oz * oz);
    double ew, ex, ey, ez, n_q;
    if (ang < 1e-12) {
        ew = 1.0; ex = 0.5 * ox; ey = 0.5 * oy; ez = 0.5 * oz;
        double n_e = sqrt(ew * ew + ex * ex + ey * ey + ez * ez);
        ew = ew / n_e; ex = ex / n_e; ey = ey / n_e; ez = ez / n_e;
    } else {
        ew = cos(0.5 * ang);
        double s = sin(0.5 * ang) / ang;
        ex = s * ox; ey = s * oy; ez = s * oz;
    }
    int lowpass = P[P_LOWPASS] != 0.0;
    const double *pq = lowpass ? S + S_QI : S + S_Q;
    double pw = pq[0], px = pq[1], py = pq[2], pz = pq[3];
    double w = pw * ew - px * ex - py * ey - pz * ez;
    double x = pw * ex + px * ew + py * ez - pz * ey;
    double y = pw * ey - px * ez + py * ew + pz * ex;
    double z = pw * ez + px * ey - py * ex + pz * ew;
    n_q = sqrt(w * w + x * x + y * y + z * z);
    w = w / n_q; x = x / n_q; y = y / n_q; z = z / n_q;
    double ax = a[0], ay = a[1], az = a[2];
    double a_norm = sqrt(ax * ax + ay * ay + az * az);
    double iw = 0, ix = 0, iy = 0, iz = 0, dw = 0, dx = 0, dy = 0, dz = 0;
    double aix = 0, aiy = 0, aiz = 0;
    if (lowpass) {
        iw = w; ix = x; iy = y; iz = z;
        S[S_QI] = iw; S[S_QI + 1] = ix; S[S_QI + 2] = iy; S[S_QI + 3] = iz;
        dw = S[S_QD]; dx = S[S_QD + 1]; dy = S[S_QD + 2]; dz = S[S_QD + 3];
        w = dw * iw - dx * ix - dy * iy - dz * iz;
        x = dw * ix + dx * iw + dy * iz - dz * iy;
        y = dw * iy - dx * iz + dy * iw + dz * ix;
        z = dw * iz + dx * iy - dy * ix + dz * iw;
        n_q = sqrt(w * w + x * x + y * y + z * z);
        w = w / n_q; x = x / n_q; y = y / n_q; z = z / n_q;
        aix = (1.0 - 2.0 * (iy * iy + iz * iz)) * ax + 2.0 * (ix * iy - iw * iz) * ay;
        aix += 2.0 * (ix * iz + iw * iy) * az;
        aiy = 2.0 * (ix * iy + iw * iz) * ax + (1.0 - 2.0 * (ix * ix + iz * iz)) * ay;
        aiy += 2.0 * (iy * iz - iw * ix) * az;
        aiz = 2.0 * (ix * iz - iw * iy) * ax + 2.0 * (iy * iz + iw * ix) * ay;
        aiz += (1.0 - 2.0 * (ix * ix + iy * iy)) * az;
    }
    /* correction: R̂ of the predicted q̂ */
    double r00 = 1.0 - 2.0 * (y * y + z * z);
    double r01 = 2.0 * (x * y - w * z);
    double r02 = 2.0 * (x * z + w * y);
    double r10 = 2.0 * (x * y + w * z);
    double r11 = 1.0 - 2.0 * (x * x + z * z);
    double r12 = 2.0 * (y * z - w * x);
    double r20 = 2.0 * (x * z - w * y);
    double r21 = 2.0 * (y * z + w * x);
    double r22 = 1.0 - 2.0 * (x * x + y * y);
    double aex, aey;
    if (!lowpass || compensated) {
        if (lowpass) {
            S[S_AI] = aix; S[S_AI + 1] = aiy; S[S_AI + 2] = aiz;
        }
        aex = (r00 * ax + r01 * ay + r02 * az) / a_norm;
        aey = (r10 * ax + r11 * ay + r12 * az) / a_norm;
    } else {
        double alpha = 1.0 - exp(-dt / P[P_TAU]);
        double Ax = S[S_AI], Ay = S[S_AI + 1], Az = S[S_AI + 2];
        Ax += alpha * (aix - Ax);
        Ay += alpha * (aiy - Ay);
        Az += alpha * (aiz - Az);
        S[S_AI] = Ax; S[S_AI + 1] = Ay; S[S_AI + 2] = Az;
        aex = (1.0 - 2.0 * (dy * dy + dz * dz)) * Ax + 2.0 * (dx * dy - dw * dz) * Ay;
        aex += 2.0 * (dx * dz + dw * dy) * Az;
        aey = 2.0 * (dx * dy + dw * dz) * Ax + (1.0 - 2.0 * (dx * dx + dz * dz)) * Ay;
        aey += 2.0 * (dy * dz - dw * dx) * Az;
        double aez = 2.0 * (dx * dz - dw * dy) * Ax + 2.0 * (dy * dz + dw * dx) * Ay;
        aez += (1.0 - 2.0 * (dx * dx + dy * dy)) * Az;
        double n_a = sqrt(aex * aex + aey * aey + aez * aez);
        aex = aex / n_a; aey = aey / n_a;
    }
    double ea0 = -aey, ea1 = aex;
    if (P[P_ACC_GATE_ON] != 0.0) {
        double d = (a_norm - P[P_ACC_NORM_REF]) / P[P_ACC_GATE];
        double w_a = 1.0 / (1.0 + d * d);
        ea0 *= w_a;
        ea1 *= w_a;
    }
    int flags = 0;
    double boost = 1.0;
    double mex = 0, mey = 0, mez = 0;
    if (m != NULL) {
        double mx = m[0], my = m[1], mz = m[2];
        double m_norm = sqrt(mx * mx + my * my + mz * mz);
        mex = (r00 * mx + r01 * my + r02 * mz) / m_norm;
        mey = (r10 * mx + r11 * my + r12 * mz) / m_norm;
        mez = (r20 * mx + r21 * my + r22 * mz) / m_norm;
        if (P[P_MD_ON] == 0.0) {
            int disturbed = 0;
            if (P[P_NORM_GATE_ON] != 0.0 && fabs(m_norm / P[P_NORM_REF] - 1.0) > P[P_NORM_TOL])
                disturbed = 1;
            if (!disturbed && P[P_DIP_GATE_ON] != 0.0) {
                double dip = -asin(fmax(-1.0, fmin(1.0, mez)));
                if (fabs(dip - P[P_DIP_REF]) > P[P_DIP_TOL])
                    disturbed = 1;
            }
            flags = disturbed ? 2 : 1;
        } else {
            S[S_TINIT] += dt;
            double dip = -asin(fmax(-1.0, fmin(1.0, mez)));
            double n_ref = S[S_NREF];
            if (fabs(m_norm - n_ref) > P[P_MD_NORM_TOL] * n_ref
                || fabs(dip - S[S_DREF]) > P[P_MD_DIP_TOL]) {
                mag_disturbed_step(S, P, m_norm, dip, dt, ang);
                flags = 2;
            } else {
                if (fabs(m_norm - n_ref) <= P[P_MD_REF_BAND] * P[P_MD_NORM_TOL] * n_ref
                    && fabs(dip - S[S_DREF]) <= P[P_MD_REF_BAND] * P[P_MD_DIP_TOL]) {
                    double k = dt / P[P_MD_REF_TAU];
                    S[S_NREF] = n_ref + k * (m_norm - n_ref);
                    S[S_DREF] += k * (dip - S[S_DREF]);
                }
                flags = 1;
                if (S[S_DTIME] > 0.0 || S[S_RECOV] > 0.0 || S[S_TINIT] < P[P_TAU_H])
                    boost = mag_recovery(S, P, dt);
            }
        }
    }
    S[S_HGAIN] = boost;
    const double *ka = flags == 1 ? P + P_KA : P + P_KACC;
    double c2 = -2.0 * dt / P[P_DT_NOM];
    double p0 = -c2 * (ka[0] * ea0 + ka[1] * ea1);
    double p1 = -c2 * (ka[2] * ea0 + ka[3] * ea1);
    double p2 = -c2 * (ka[4] * ea0 + ka[5] * ea1);
    double h3 = ka[6] * ea0 + ka[7] * ea1;
    double h4 = ka[8] * ea0 + ka[9] * ea1;
    double h5 = ka[10] * ea0 + ka[11] * ea1;
    if (flags == 1) {
        double c = P[P_BE_C], s = P[P_BE_S];
        double eb0 = c * mez + s * mey;
        double eb1 = -s * mex;
        double eb2 = -c * mex;
        const double *kb = P + P_KB;
        double p2_b;
        if (P[P_KB_HEADING_ONLY] != 0.0) {
            p2_b = -c2 * (kb[6] * eb0 + kb[7] * eb1 + kb[8] * eb2);
            h5 += kb[15] * eb0 + kb[16] * eb1 + kb[17] * eb2;
        } else {
            p0 += -c2 * (kb[0] * eb0 + kb[1] * eb1 + kb[2] * eb2);
            p1 += -c2 * (kb[3] * eb0 + kb[4] * eb1 + kb[5] * eb2);
            p2_b = -c2 * (kb[6] * eb0 + kb[7] * eb1 + kb[8] * eb2);
            h3 += kb[9] * eb0 + kb[10] * eb1 + kb[11] * eb2;
            h4 += kb[12] * eb0 + kb[13] * eb1 + kb[14] * eb2;
            h5 += kb[15] * eb0 + kb[16] * eb1 + kb[17] * eb2;
        }
        p2 += p2_b;
        if (P[P_MD_ON] != 0.0) { /* MagDisturbance: recovery gain and heading-rate cap */
            p2 += (boost - 1.0) * p2_b;
            double cap = P[P_MD_RATE_MAX] * dt;
            if (p2 > cap)
                p2 = cap;
            else if (p2 < -cap)
                p2 = -cap;
        }
    }
    double e[4];
    if (P[P_SELECTIVE] != 0.0) {
        quat_exp(p0, p1, 0.0, e);
        double fw, fz;
        if (fabs(p2) < 1e-12) {
            double n_e = sqrt(1.0 + 0.25 * p2 * p2);
            fw = 1.0 / n_e; fz = 0.5 * p2 / n_e;
        } else {
            fw = cos(0.5 * p2); fz = sin(0.5 * p2);
        }
        double e0 = fw * e[0], e1 = fw * e[1] - fz * e[2], e2 = fw * e[2] + fz * e[1];
        double e3 = fz * e[0];
        e[0] = e0; e[1] = e1; e[2] = e2; e[3] = e3;
    } else {
        quat_exp(p0, p1, p2, e);
    }
    ew = e[0]; ex = e[1]; ey = e[2]; ez = e[3];
    double tw, tx, ty, tz;
    if (lowpass) {
        tw = S[S_QD]; tx = S[S_QD + 1]; ty = S[S_QD + 2]; tz = S[S_QD + 3];
    } else {
        tw = w; tx = x; ty = y; tz = z;
    }
    w = ew * tw - ex * tx - ey * ty - ez * tz;
    x = ew * tx + ex * tw + ey * tz - ez * ty;
    y = ew * ty - ex * tz + ey * tw + ez * tx;
    z = ew * tz + ex * ty - ey * tx + ez * tw;
    n_q = sqrt(w * w + x * x + y * y + z * z);
    w = w / n_q; x = x / n_q; y = y / n_q; z = z / n_q;
    if (lowpass) {
        S[S_QD] = w; S[S_QD + 1] = x; S[S_QD + 2] = y; S[S_QD + 3] = z;
        tw = w; tx = x; ty = y; tz = z;
        w = tw * iw - tx * ix - ty * iy - tz * iz;
        x = tw * ix + tx * iw + ty * iz - tz * iy;
        y = tw * iy - tx * iz + ty * iw + tz * ix;
        z = tw * iz + tx * iy - ty * ix + tz * iw;
        n_q = sqrt(w * w + x * x + y * y + z * z);
        w = w / n_q; x = x / n_q; y = y / n_q; z = z / n_q;
    }
    S[S_Q] = w; S[S_Q + 1] = x; S[S_Q + 2] = y; S[S_Q + 3] = z;
    double hb = 0.5 * c2;
    h3 *= hb;
    h4 *= hb;
    h5 *= hb;
    bx -= r00 * h3 + r10 * h4 + r20 * h5;
    by -= r01 * h3 + r11 * h4 + r21 * h5;
    bz -= r02 * h3 + r12 * h4 + r22 * h5;
    if (P[P_REST_BIAS] != 0.0) {
        /* zero-angular-rate update (Rincf._rest_update) */
        double alpha = dt / P[P_REST_LP_TAU];
        if (alpha > 1.0)
            alpha = 1.0;
        double wl0 = S[S_WLP], wl1 = S[S_WLP + 1], wl2 = S[S_WLP + 2];
        double al0 = S[S_ALP], al1 = S[S_ALP + 1], al2 = S[S_ALP + 2];
        wl0 += alpha * (gx - wl0);
        wl1 += alpha * (gy - wl1);
        wl2 += alpha * (gz - wl2);
        al0 += alpha * (ax - al0);
        al1 += alpha * (ay - al1);
        al2 += alpha * (az - al2);
        S[S_WLP] = wl0; S[S_WLP + 1] = wl1; S[S_WLP + 2] = wl2;
        S[S_ALP] = al0; S[S_ALP + 1] = al1; S[S_ALP + 2] = al2;
        double d0 = gx - wl0, d1 = gy - wl1, d2 = gz - wl2;
        double q0 = ax - al0, q1 = ay - al1, q2 = az - al2;
        if (wl0 * wl0 + wl1 * wl1 + wl2 * wl2 < P[P_REST_GYRO_MAX2]
            && d0 * d0 + d1 * d1 + d2 * d2 < P[P_REST_GYRO_TOL2]
            && q0 * q0 + q1 * q1 + q2 * q2 < P[P_REST_ACC_TOL2])
            S[S_REST] += dt;
        else
            S[S_REST] = 0.0;
        if (S[S_REST] >= P[P_REST_TIME]) {
            double k = dt / P[P_REST_BIAS_TAU];
            if (k > 1.0)
                k = 1.0;
            bx += k * (wl0 - bx);
            by += k * (wl1 - by);
            bz += k * (wl2 - bz);
        }
    }
    S[S_B] = bx; S[S_B + 1] = by; S[S_B + 2] = bz;
    return flags;
}

/* A writable (state) or read-only float64 buffer of exactly n doubles (n < 0: any). */
static int get_doubles(PyObject *obj, Py_buffer *view, int writable, Py_ssize_t n,
                       const char *what)
{
    int fl = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, fl) < 0)
        return -1;
    const char *f = view->format;
    if (view->itemsize != 8 || f == NULL || !(f[0] == 'd' || (f[0] == '<' && f[1] == 'd')
                                              || (f[0] == '=' && f[1] == 'd'))
        || (n >= 0 && view->len != n * 8)) {
        PyErr_Format(PyExc_ValueError, "%s: expected %zd float64 values", what, n);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

/* A 3-sequence of floats into v; -1 with an exception otherwise. */
static int get_vec3(PyObject *obj, double *v)
{
    PyObject *seq = PySequence_Fast(obj, "expected a 3-sequence of floats");
    if (seq == NULL)
        return -1;
    if (PySequence_Fast_GET_SIZE(seq) != 3) {
        Py_DECREF(seq);
        PyErr_SetString(PyExc_ValueError, "expected a 3-sequence of floats");
        return -1;
    }
    PyObject **it = PySequence_Fast_ITEMS(seq);
    for (int i = 0; i < 3; i++) {
        v[i] = PyFloat_AsDouble(it[i]);
        if (v[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(seq);
            return -1;
        }
    }
    Py_DECREF(seq);
    return 0;
}

static PyObject *py_step(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 7) {
        PyErr_SetString(PyExc_TypeError, "step(S, P, dt, g, a, m, compensated)");
        return NULL;
    }
    double g[3], a[3], m[3];
    double dt = PyFloat_AsDouble(args[2]);
    if (dt == -1.0 && PyErr_Occurred())
        return NULL;
    if (get_vec3(args[3], g) < 0 || get_vec3(args[4], a) < 0)
        return NULL;
    int has_mag = args[5] != Py_None;
    if (has_mag && get_vec3(args[5], m) < 0)
        return NULL;
    int comp = PyObject_IsTrue(args[6]);
    if (comp < 0)
        return NULL;
    Py_buffer bs, bp;
    if (get_doubles(args[0], &bs, 1, S_LEN, "state") < 0)
        return NULL;
    if (get_doubles(args[1], &bp, 1, P_LEN, "parameters") < 0) {
        PyBuffer_Release(&bs);
        return NULL;
    }
    int flags = rincf_step((double *)bs.buf, (double *)bp.buf, dt, g, a,
                           has_mag ? m : NULL, comp);
    PyBuffer_Release(&bp);
    PyBuffer_Release(&bs);
    return PyLong_FromLong(flags);
}

static PyObject *py_run(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 11 && nargs != 12) {
        PyErr_SetString(PyExc_TypeError,
                        "run(S, P, t, g, a, m, max_dt, t_prev, q_out, b_out, flags_out"
                        "[, hgain_out])");
        return NULL;
    }
    double max_dt = PyFloat_AsDouble(args[6]);
    double t_prev = PyFloat_AsDouble(args[7]);
    if (PyErr_Occurred())
        return NULL;
    Py_buffer v[10];
    int got = 0;
    PyObject *result = NULL;
    if (get_doubles(args[0], &v[0], 1, S_LEN, "state") < 0)
        goto done;
    got = 1;
    if (get_doubles(args[1], &v[1], 1, P_LEN, "parameters") < 0)
        goto done;
    got = 2;
    if (get_doubles(args[2], &v[2], 0, -1, "t") < 0)
        goto done;
    got = 3;
    Py_ssize_t n = v[2].len / 8;
    if (get_doubles(args[3], &v[3], 0, 3 * n, "gyro") < 0)
        goto done;
    got = 4;
    if (get_doubles(args[4], &v[4], 0, 3 * n, "acc") < 0)
        goto done;
    got = 5;
    int has_mag = args[5] != Py_None;
    if (has_mag) {
        if (get_doubles(args[5], &v[5], 0, 3 * n, "mag") < 0)
            goto done;
    } else if (PyObject_GetBuffer(args[2], &v[5], PyBUF_SIMPLE) < 0) {
        goto done; /* placeholder so that the release loop stays uniform */
    }
    got = 6;
    if (get_doubles(args[8], &v[6], 1, 4 * n, "q_out") < 0)
        goto done;
    got = 7;
    if (get_doubles(args[9], &v[7], 1, 3 * n, "b_out") < 0)
        goto done;
    got = 8;
    if (PyObject_GetBuffer(args[10], &v[8], PyBUF_WRITABLE | PyBUF_C_CONTIGUOUS) < 0)
        goto done;
    got = 9;
    if (v[8].len != n) {
        PyErr_SetString(PyExc_ValueError, "flags_out: expected N bytes (uint8)");
        goto done;
    }
    int has_hgain = nargs == 12 && args[11] != Py_None;
    if (has_hgain) {
        if (get_doubles(args[11], &v[9], 1, n, "hgain_out") < 0)
            goto done;
        got = 10;
    }
    {
        double *S = (double *)v[0].buf;
        double *P = (double *)v[1].buf; /* written on a new magnetic field (b_e) */
        const double *t = (const double *)v[2].buf;
        const double *G = (const double *)v[3].buf, *A = (const double *)v[4].buf;
        const double *M = has_mag ? (const double *)v[5].buf : NULL;
        double *qo = (double *)v[6].buf, *bo = (double *)v[7].buf;
        unsigned char *fo = (unsigned char *)v[8].buf;
        double *ho = has_hgain ? (double *)v[9].buf : NULL;
        long rejected = 0;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t k = 0; k < n; k++) {
            const double *g = G + 3 * k, *a = A + 3 * k;
            double tk = t[k];
            double aa = a[0] * a[0] + a[1] * a[1] + a[2] * a[2];
            int flags = 0;
            if (isfinite(tk + g[0] * g[0] + g[1] * g[1] + g[2] * g[2] + aa) && aa >= 1e-12
                && tk > t_prev) {
                const double *m = M ? M + 3 * k : NULL;
                if (m != NULL) {
                    double mm = m[0] * m[0] + m[1] * m[1] + m[2] * m[2];
                    if (!(isfinite(mm) && mm >= 1e-18))
                        m = NULL;
                }
                double dt = tk - t_prev;
                if (dt > max_dt)
                    dt = max_dt;
                flags = rincf_step(S, P, dt, g, a, m, 0);
                t_prev = tk;
            } else {
                rejected++;
            }
            for (int i = 0; i < 4; i++)
                qo[4 * k + i] = S[S_Q + i];
            for (int i = 0; i < 3; i++)
                bo[3 * k + i] = S[S_B + i];
            fo[k] = (unsigned char)flags;
            if (ho != NULL)
                ho[k] = S[S_HGAIN];
        }
        Py_END_ALLOW_THREADS
        result = Py_BuildValue("(ld)", rejected, t_prev);
    }
done:
    for (int i = 0; i < got; i++)
        PyBuffer_Release(&v[i]);
    return result;
}

/* ---------------------------------------------------------------------------------------
 * One propagation of covariance.RincfCovariance (its _propagate_py, the numpy form, says
 * what each block is): P_out = sym(U (Φ P Φᵀ + W) Uᵀ) of the 15-state error
 * z = (δμ, β, e, ν̄, n_b). The same matrices, built from the same expressions; the
 * products are summed in index order (numpy's BLAS blocks them otherwise: the two agree
 * to rounding, ~1e-16 relative, not bit for bit; the tests check 1e-12).
 *
 *   cov_propagate(P_in, consts, P_out, dt, s, gamma, heading_gain, wx, wy, wz,
 *                 lowpass, mag_used, new)
 *       P_in, P_out: (15, 15) float64 (P_in is read only); consts: COV_LEN float64,
 *       K_a, K_b, K_acc (6x3 each, row-major), C_a, C_b, N_a, N_b (3x3), r_b1, q_mu,
 *       q_beta, r_a1 (layout COV_* below, covariance.py builds it); (wx, wy, wz): Î_ω
 *       [rad/s] in the earth frame.
 */
enum { COV_KA = 0, COV_KB = 18, COV_KACC = 36, COV_CA = 54, COV_CB = 63, COV_NA = 72,
       COV_NB = 81, COV_RB1 = 90, COV_QMU = 91, COV_QBETA = 92, COV_RA1 = 93, COV_LEN = 94 };
#define CN 15

/* out = A M Aᵀ (CN x CN, row-major), sums in index order */
static void congruence(const double *A, const double *M, double *out)
{
    double T[CN * CN];
    for (int i = 0; i < CN; i++)
        for (int j = 0; j < CN; j++) {
            double acc = 0.0;
            for (int k = 0; k < CN; k++)
                acc += A[i * CN + k] * M[k * CN + j];
            T[i * CN + j] = acc;
        }
    for (int i = 0; i < CN; i++)
        for (int j = 0; j < CN; j++) {
            double acc = 0.0;
            for (int k = 0; k < CN; k++)
                acc += T[i * CN + k] * A[j * CN + k];
            out[i * CN + j] = acc;
        }
}

/* c (3x3) = a (3x3, row stride sa) b (3x3) */
static void mul33(const double *a, int sa, const double *b, double *c)
{
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            c[3 * i + j] = a[sa * i] * b[j] + a[sa * i + 1] * b[3 + j] + a[sa * i + 2] * b[6 + j];
}

static void cov_propagate(const double *Pin, const double *K, double *Pout, double dt, double s,
                          double gamma, double hg, const double *w, int lowpass, int mag_used,
                          int is_new)
{
    enum { MU = 0, BETA = 3, LAG = 6, NU = 9, NB = 12 };
    double Phi[CN * CN], P[CN * CN], U[CN * CN], Q[CN * CN];
    for (int i = 0; i < CN * CN; i++) {
        Phi[i] = 0.0;
        U[i] = 0.0;
        P[i] = Pin[i];
    }
    for (int i = 0; i < CN; i++)
        Phi[i * CN + i] = U[i * CN + i] = 1.0;
    /* Φ: δμ, e -= ½Δt β; β rotated by exp(Δt [Î_ω]×) (so3_exp); e, ν̄ decay by γ */
    double phi[3] = {w[0] * dt, w[1] * dt, w[2] * dt};
    double angle = sqrt(phi[0] * phi[0] + phi[1] * phi[1] + phi[2] * phi[2]);
    double Kx[9] = {0.0, -phi[2], phi[1], phi[2], 0.0, -phi[0], -phi[1], phi[0], 0.0};
    double KK[9];
    mul33(Kx, 3, Kx, KK);
    double c1, c2;
    if (angle < 1e-9) {
        c1 = 1.0;
        c2 = 0.5;
    } else {
        c1 = sin(angle) / angle;
        c2 = (1.0 - cos(angle)) / (angle * angle);
    }
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            double e = (i == j ? 1.0 : 0.0) + (angle < 1e-9 ? Kx[3 * i + j] : c1 * Kx[3 * i + j]);
            Phi[(BETA + i) * CN + BETA + j] = e + c2 * KK[3 * i + j];
        }
    for (int i = 0; i < 3; i++) {
        Phi[(MU + i) * CN + BETA + i] = -0.5 * dt;
        Phi[(LAG + i) * CN + BETA + i] = lowpass ? -0.5 * dt : 0.0;
        Phi[(LAG + i) * CN + LAG + i] = gamma;
        Phi[(NU + i) * CN + NU + i] = gamma;
    }
    if (mag_used && is_new) { /* a new magnetometer sample: its noise, uncorrelated */
        for (int i = NB; i < CN; i++)
            for (int j = 0; j < CN; j++)
                P[i * CN + j] = P[j * CN + i] = 0.0;
        for (int i = NB; i < CN; i++)
            P[i * CN + i] = K[COV_RB1] / dt;
    }
    congruence(Phi, P, Q);
    double q_mu = K[COV_QMU] * dt;
    double q_beta = K[COV_QBETA] * dt;
    double q_nu = (1.0 - gamma) * (1.0 - gamma) * K[COV_RA1] / dt;
    for (int i = 0; i < 3; i++) {
        Q[(MU + i) * CN + MU + i] += q_mu;
        if (lowpass) {
            Q[(MU + i) * CN + LAG + i] += q_mu;
            Q[(LAG + i) * CN + MU + i] += q_mu;
            Q[(LAG + i) * CN + LAG + i] += q_mu;
        }
        Q[(BETA + i) * CN + BETA + i] += q_beta;
        Q[(NU + i) * CN + NU + i] += q_nu;
    }
    /* U: the correction by G_a = s K_a (or s K_acc) and G_b = s K_b (heading row × hg) */
    double Ga[18], Gb[18];
    const double *Ka = mag_used ? K + COV_KA : K + COV_KACC;
    for (int i = 0; i < 18; i++)
        Ga[i] = s * Ka[i];
    if (mag_used) {
        for (int i = 0; i < 18; i++)
            Gb[i] = s * K[COV_KB + i];
        if (hg != 1.0)
            for (int j = 0; j < 3; j++)
                Gb[6 + j] *= hg;
    }
    for (int r = 0; r < 2; r++) { /* rows 0-2 (δμ) and 3-5 (β) */
        double GaCa[9], GaNa[9], GbCb[9], GbNb[9];
        mul33(Ga + 9 * r, 3, K + COV_CA, GaCa);
        mul33(Ga + 9 * r, 3, K + COV_NA, GaNa);
        if (mag_used) {
            mul33(Gb + 9 * r, 3, K + COV_CB, GbCb);
            mul33(Gb + 9 * r, 3, K + COV_NB, GbNb);
        }
        for (int i = 0; i < 3; i++)
            for (int j = 0; j < 3; j++) {
                int row = (3 * r + i) * CN;
                double u_mu = -GaCa[3 * i + j];
                if (mag_used)
                    u_mu -= GbCb[3 * i + j];
                if (r == 0 && i == j)
                    u_mu += 1.0;
                U[row + MU + j] = u_mu;
                U[row + LAG + j] = GaCa[3 * i + j];
                U[row + NU + j] = -GaNa[3 * i + j];
                U[row + NB + j] = mag_used ? -GbNb[3 * i + j] : 0.0;
            }
    }
    congruence(U, Q, P);
    for (int i = 0; i < CN; i++)
        for (int j = 0; j < CN; j++)
            Pout[i * CN + j] = 0.5 * (P[i * CN + j] + P[j * CN + i]);
}

static PyObject *py_cov_propagate(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    (void)self;
    if (nargs != 13) {
        PyErr_SetString(PyExc_TypeError,
                        "cov_propagate(P_in, consts, P_out, dt, s, gamma, heading_gain, wx, wy, "
                        "wz, lowpass, mag_used, new)");
        return NULL;
    }
    double d[7];
    for (int i = 0; i < 7; i++)
        d[i] = PyFloat_AsDouble(args[3 + i]);
    int flags[3];
    for (int i = 0; i < 3; i++)
        flags[i] = PyObject_IsTrue(args[10 + i]);
    if (PyErr_Occurred() || flags[0] < 0 || flags[1] < 0 || flags[2] < 0)
        return NULL;
    Py_buffer v[3];
    if (get_doubles(args[0], &v[0], 0, CN * CN, "P_in") < 0)
        return NULL;
    if (get_doubles(args[1], &v[1], 0, COV_LEN, "consts") < 0) {
        PyBuffer_Release(&v[0]);
        return NULL;
    }
    if (get_doubles(args[2], &v[2], 1, CN * CN, "P_out") < 0) {
        PyBuffer_Release(&v[0]);
        PyBuffer_Release(&v[1]);
        return NULL;
    }
    if (v[2].buf == v[0].buf) {
        PyErr_SetString(PyExc_ValueError, "P_out must not be P_in");
    } else {
        cov_propagate((const double *)v[0].buf, (const double *)v[1].buf, (double *)v[2].buf,
                      d[0], d[1], d[2], d[3], d + 4, flags[0], flags[1], flags[2]);
    }
    for (int i = 0; i < 3; i++)
        PyBuffer_Release(&v[i]);
    if (PyErr_Occurred())
        return NULL;
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"step", (PyCFunction)(void (*)(void))py_step, METH_FASTCALL,
     "step(S, P, dt, g, a, m, compensated) -> flags (0 no mag, 1 mag used, 2 disturbed)"},
    {"run", (PyCFunction)(void (*)(void))py_run, METH_FASTCALL,
     "run(S, P, t, g, a, m, max_dt, t_prev, q_out, b_out, flags_out[, hgain_out]) -> "
     "(rejected, t_last)"},
    {"cov_propagate", (PyCFunction)(void (*)(void))py_cov_propagate, METH_FASTCALL,
     "cov_propagate(P_in, consts, P_out, dt, s, gamma, heading_gain, wx, wy, wz, lowpass, "
     "mag_used, new): one RincfCovariance propagation into P_out"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_rincf_kernel",
    "Compiled RincfFast step (see relloc_filters.core.attitude.rincf_fast).", -1, methods,
};

PyMODINIT_FUNC PyInit__rincf_kernel(void)
{
    PyObject *mod = PyModule_Create(&module);
    if (mod == NULL)
        return NULL;
    if (PyModule_AddIntConstant(mod, "S_LEN", S_LEN) < 0
        || PyModule_AddIntConstant(mod, "P_LEN", P_LEN) < 0
        || PyModule_AddIntConstant(mod, "RUN_HGAIN", 1) < 0
        || PyModule_AddIntConstant(mod, "COV_LEN", COV_LEN) < 0) {
        Py_DECREF(mod);
        return NULL;
    }
    return mod;
}
