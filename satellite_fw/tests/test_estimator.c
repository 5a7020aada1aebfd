/* Kalman filters against a step computed by hand (estimator.h equations, 3DOF numbers); the full
 * 6DOF/3DOF agreement with the Python reference is tests/test_estimator_filters.py (build/est_replay). */
#include "estimator.h"
#include "fakes.h"

static void test_first_sample_then_one_hand_computed_step(void **state)
{
    (void)state;
    const struct tfr_vehicle *v = vehicle_find("3dof"); /* m 12.4 kg, F 0.1 N, T 1 s; sigma_r 2 mm */
    struct estimator e;
    estimator_init(&e, v);
    double x[13];
    struct est_sample s = fake_sample_3dof(0.1, 0.2, 0.3);
    estimator_step(&e, NULL, 0, &s, x);
    assert_float_equal(x[0], 0.1, 0.0);
    assert_float_equal(x[1], 0.2, 0.0);
    assert_float_equal(x[2], 0.0, 0.0);
    assert_float_equal(x[4], 0.3, 0.0);
    assert_float_equal(e.P[0][0], 4e-6, 1e-18);  /* sigma_r^2 */
    assert_float_equal(e.P[1][1], 1e-4, 1e-18);  /* v0_sigma^2 */
    /* thruster 1 (+x body) fired 0.1 s at theta = 0.3: a = 0.1 / 12.4 [m/s^2] along (cos 0.3, sin 0.3)
     *   dv = a tau,  dr = a tau (T - tau / 2) = a 0.1 0.95 */
    double on[6] = {0.1, 0, 0, 0, 0, 0};
    double a = 0.1 / 12.4, c = cos(0.3), sn = sin(0.3);
    double dv = a * 0.1, dr = a * 0.1 * 0.95;
    /* 3DOF has the disturbance state (table slope): z = [r, v, d], P0 = diag(sigma_r^2, v0^2, d0^2),
     * F = [[1, 1, 1/2], [0, 1, 1], [0, 0, 1]] (T = 1 s).
     * P- = F P F^T + Q + Qt, Q = s_a [[1/3, 1/2], [1/2, 1]] (+ s_d^2 on d), Qt = s_t^2 [[h^2, h g], [h g, g^2]],
     * g = F / m tau, h = g (T - tau / 2):  P00 = sr^2 + v0^2 + d0^2/4 + ..,  P10 = v0^2 + d0^2/2 + ..,
     * P20 = d0^2/2 */
    assert_true(e.dist);
    double st2 = v->est_thrust_sigma * v->est_thrust_sigma, g1 = a * 0.1, h1 = g1 * 0.95;
    double sa = v->est_accel_psd, d2 = v->est_dist0_sigma_m_s2 * v->est_dist0_sigma_m_s2;
    assert_float_equal(e.P[2][2], d2, 1e-24);
    double P00 = 4e-6 + 1e-4 + d2 / 4 + sa / 3 + st2 * h1 * h1, P10 = 1e-4 + d2 / 2 + sa / 2 + st2 * h1 * g1;
    double K0 = P00 / (P00 + 4e-6), K1 = P10 / (P00 + 4e-6), K2 = d2 / 2 / (P00 + 4e-6);
    struct est_sample s2 = fake_sample_3dof(0.101, 0.2005, 0.31);
    estimator_step(&e, on, 0, &s2, x);
    double rx = 0.1 + dr * c, ry = 0.2 + dr * sn;
    assert_float_equal(x[0], rx + K0 * (0.101 - rx), 1e-12);
    assert_float_equal(x[1], ry + K0 * (0.2005 - ry), 1e-12);
    assert_float_equal(x[2], dv * c + K1 * (0.101 - rx), 1e-12);
    assert_float_equal(x[3], dv * sn + K1 * (0.2005 - ry), 1e-12);
    double d[3];
    estimator_disturbance(&e, d);
    assert_float_equal(d[0], K2 * (0.101 - rx), 1e-15);
    assert_float_equal(d[1], K2 * (0.2005 - ry), 1e-15);
    /* planar attitude filter: one gyro sample 0 over dt = T = 1 s, then the fix 0.31:
     * Pa00- = s_att^2 + dt^2 s_b0^2 + (s_w dt)^2, K = Pa00- / (Pa00- + s_att^2), theta = 0.3 + K 0.01 */
    double ra = v->est_sigma_att_rad * v->est_sigma_att_rad, pa = ra + v->est_bias0_sigma_rad_s *
        v->est_bias0_sigma_rad_s + v->est_sigma_gyro_rad_s * v->est_sigma_gyro_rad_s;
    assert_float_equal(x[4], 0.3 + pa / (pa + ra) * 0.01, 1e-12);
    assert_float_equal(e.att_y[0], 0.01, 1e-12); /* the innovation is kept */
    assert_float_equal(e.P[0][0], (1 - K0) * P00, 1e-15);
    /* a failed thruster's on-time is ignored by the prediction */
    struct estimator e2;
    estimator_init(&e2, v);
    estimator_step(&e2, NULL, 0, &s, x);
    estimator_step(&e2, on, 1u << 0, &s, x);
    assert_float_equal(x[2], 0.0, 1e-15);
}

static void test_6dof_quaternion_renormalised_or_kept(void **state)
{
    (void)state;
    const struct tfr_vehicle *v = vehicle_find("6dof");
    struct estimator e;
    estimator_init(&e, v);
    double x[13];
    struct est_sample s = {.pos = {-0.3, -0.3, -0.3}, .att = {0, 0, 0, 2.0}, .rate = {0.01, 0.02, 0.03}};
    estimator_step(&e, NULL, 0, &s, x);
    assert_float_equal(x[9], 1.0, 1e-15); /* renormalised */
    assert_float_equal(x[12], 0.03, 0.0);  /* first period: the sample, bias estimate 0 */
    struct est_sample bad = s;
    memset(bad.att, 0, sizeof bad.att); /* all-zero attitude: invalid, no update (propagation only) */
    memset(bad.rate, 0, sizeof bad.rate);
    estimator_step(&e, NULL, 0, &bad, x);
    /* trapezoid of w_prev = (0.01, 0.02, 0.03) and 0 over 1 s: rotation by (0.005, 0.01, 0.015) rad */
    double ang = sqrt(0.005 * 0.005 + 0.01 * 0.01 + 0.015 * 0.015);
    assert_float_equal(x[9], cos(ang / 2), 1e-15);
    assert_float_equal(x[8], sin(ang / 2) / ang * 0.015, 1e-15);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_first_sample_then_one_hand_computed_step),
        cmocka_unit_test(test_6dof_quaternion_renormalised_or_kept),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
