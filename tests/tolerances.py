"""Every tolerance of the test suite, with why it is what it is."""

import numpy as np

# Renderers and backends take the same samples; with ERT off they differ only
# in float32 summation order (sort-last compositing regroups the same terms).
PARITY = 1e-4

# The float64 numpy reference against the float32 kernels: positions and
# weights rounded differently, ~1e-6 relative per sample over up to a few
# hundred samples.
REFERENCE = 2e-4

# One picture from two storages of the same image (mirrored or permuted axes, a
# direction matrix): the same field at the same world points, but index-space
# positions rounded differently, so float32 noise, and a sample exactly on the
# domain's boundary may fall in or out.
SAME_PICTURE = 2e-3


def ert_bound(ert: float) -> float:
    """With ERT on, a ray may stop one sample apart: the remaining light is at most 1 - ert."""
    return (1.0 - ert) + PARITY


def hardware_bound(vol, tf, job) -> float:
    """Largest |hardware - software| per channel a correct texture path can give (docs/cuda.md).

    Weights: 8 fractional bits, so each axis' weight is off by at most 1/256
    (plus the float32 rounding of the texel coordinate). The value is then off
    by at most (Dx + Dy + Dz) / 256, D the largest difference of neighbouring
    voxels along an axis; integer texels also get an allowance for the filter's
    unspecified internal precision. The TF's slope turns that into a colour and
    opacity error, the opacity correction scales the opacity error, and front-
    to-back compositing adds at most one opacity error per sample on the ray.
    """
    d = vol.data.astype(np.float64)
    D = sum(float(np.abs(np.diff(d, axis=a)).max()) for a in range(3))
    eps_w = 1.0 / 256 + 2.0 * (max(vol.dims) + 2) * 2.0**-23
    full = {np.dtype(np.uint8): 255.0, np.dtype(np.uint16): 65535.0}.get(vol.data.dtype, 0.0)
    dv = 1.05 * eps_w * D + full * 2.0**-11
    lo, hi = tf.value_range
    t = tf.table.astype(np.float64)
    slope = float(np.abs(np.diff(t, axis=0)).max()) * (len(t) - 1) / (hi - lo)
    e, amax = job.march.opacity_exponent, float(t[:, 3].max())
    k_alpha = e * (1.0 - amax) ** (e - 1.0) if e < 1.0 else e
    n_max = int(np.ceil(float(np.linalg.norm(vol.extent)) / job.march.step)) + 2
    return slope * dv * (1.0 + k_alpha * n_max)
