"""The signature statistics of :mod:`cosim.workflows.signatures` on residuals with a known answer."""
import numpy as np
from scipy import stats

from cosim.workflows.signatures import N_BLOCKS, T_EVIDENCE, block_regression, partialled_block_coefficient


def _geometric_sweep(fs=500.0, T=20.0, f0=0.5, f1=30.0, v_amp=0.15):
    """A stroke [m] swept geometrically from ``f0`` to ``f1`` [Hz] at constant velocity amplitude [m/s], with
    its acceleration: in each of the 20 blocks nearly one frequency, so ``a ~ -omega^2 q``."""
    t = np.arange(int(T * fs)) / fs
    f = f0 * (f1 / f0) ** (t / T)
    phase = 2 * np.pi * f0 * T / np.log(f1 / f0) * ((f1 / f0) ** (t / T) - 1.0)
    q = v_amp / (2 * np.pi * f) * np.sin(phase)
    return t, q, np.gradient(np.gradient(q, t), t)


def test_the_stroke_partialled_on_the_whole_record_finds_a_spring_that_joint_block_fits_lose():
    """A residual ``k q + noise`` (k = 2500 N/m, noise 20 N: the sizes of tuned record s49) regressed on the
    stroke and the acceleration under a geometric sweep. The joint per-block fit trades the two (its t far
    below the partialled one); partialled, the stroke's coefficient is ``k`` within 4 standard errors and its
    t is far above T_EVIDENCE. On noise alone it is no more alarming than Student's t with B - 1 = 19 degrees
    of freedom: of 200 draws at most 6 beyond its 99 % quantile (2.86; 2 expected), spread below t(19)'s 1.06
    (here 0.27: the blocks' estimates differ in variance, small strokes late in the sweep, which makes the
    block t conservative, as for :func:`block_regression`)."""
    rng = np.random.default_rng(3)
    t, q, a = _geometric_sweep()
    X = np.column_stack([q - q.mean(), a])
    k = 2500.0
    r = k * q + 20.0 * rng.normal(size=len(t))
    c, tt = partialled_block_coefficient(r, X, 0)
    assert abs(c - k) < 4 * c / tt, (c, tt)
    assert tt > 4 * T_EVIDENCE, tt
    assert block_regression(r, X)[1][0] < 0.5 * tt
    q99 = stats.t.ppf(0.995, N_BLOCKS - 1)
    null = np.array([partialled_block_coefficient(20.0 * rng.normal(size=len(t)), X, 0)[1] for _ in range(200)])
    assert np.sum(np.abs(null) > q99) <= 6, np.sort(np.abs(null))[-8:]
    assert np.std(null) < 1.06, np.std(null)


def test_partialled_and_joint_block_coefficients_agree_when_nothing_is_collinear():
    """Under broadband excitation (no within-block collinearity) both estimators find the stroke coefficient,
    within 3 of the joint per-block standard errors: the partialling changes the weighting, not the model."""
    rng = np.random.default_rng(5)
    n = 10_000
    q = np.cumsum(rng.normal(size=n)) * 1e-4
    q -= np.convolve(q, np.ones(501) / 501, mode="same")  # a band-limited stroke, no slow drift
    a = rng.normal(size=n)
    X = np.column_stack([q, a])
    r = 3000.0 * q + 50.0 * a + 10.0 * rng.normal(size=n)
    c_blk, t_blk = block_regression(r, X)
    c_par, t_par = partialled_block_coefficient(r, X, 0)
    assert abs(c_par - 3000.0) < 3 * c_blk[0] / t_blk[0], (c_par, c_blk)
    assert abs(c_par - c_blk[0]) < 3 * c_blk[0] / t_blk[0], (c_par, c_blk)
