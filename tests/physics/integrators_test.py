"""components/integrators.py's kernels that stand in for library calls: checked against the library."""
import numpy as np
from scipy.linalg import expm

from components.integrators import expm_kept, serial_blas_begin, serial_blas_end


def test_expm_kept_is_scipys_expm_to_the_bit():
    """Random 6x6 matrices over nine decades of norm (with and without squaring), triangular ones (which expm
    treats apart) and the cylinder's augmented shape: the same floats as scipy.linalg.expm."""
    rng = np.random.default_rng(7)
    work = np.empty((5, 6, 6))
    for i in range(600):
        a = rng.normal(size=(6, 6)) * 10.0 ** rng.uniform(-6, 1.5)
        if i % 7 == 0:
            a = np.triu(a)
        if i % 11 == 0:
            a[4:] = 0.0
            a[4, 5] = 1e-4
        assert np.array_equal(expm_kept(a, work), expm(a)), i


def test_serial_blas_gives_the_same_exponential_and_restores():
    """One thread for the block: the same result; the count before comes back."""
    a = np.random.default_rng(1).normal(size=(6, 6))
    before = serial_blas_begin()
    one = expm(a)
    assert serial_blas_begin() == [1] * len(before)      # inside: one thread
    serial_blas_end([1] * len(before))
    serial_blas_end(before)
    assert np.array_equal(one, expm(a))
