"""Bounds shared by the tests that compare integrators or CPUs, each with its derivation."""

#: Global error constant of the divergence time of the open-loop n = 3 chain from
#: phi_i = psi_i = 20 deg (the trajectory of test_fast_path's and test_determinism's event
#: checks), s per unit rtol. An error-per-step controlled RK45 has tolerance proportionality,
#: E(rtol) ~ C rtol. Measured for both integrators (compiled, scipy) at rtol 1e-6..1e-11
#: (atol = rtol / 100) against a compiled rtol 1e-13 reference, with the host's OpenBLAS
#: kernels (AVX-512) and with OPENBLAS_CORETYPE=Haswell: C from 93 s (compiled, 1e-6) to
#: 1.5e3 s (both, 1e-11, where round-off starts to show); at the tolerances the tests use,
#: at most 294 s (1e-6, scipy) and 1.18e3 s (1e-10, scipy on the Haswell kernels). Two
#: solutions at the same rtol differ by at most E_a + E_b = 2 C rtol; C_MAX_S = 3000 s is 2x
#: the largest C measured at any tolerance.
C_MAX_S = 3000.0


def divergence_time_bound(rtol):
    """Largest difference of two RK45 divergence times at tolerance ``rtol`` (s)."""
    return 2.0 * C_MAX_S * rtol
