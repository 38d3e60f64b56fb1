"""Images and sample counts bitwise equal to the renders stored in tests/data/golden.npz,
with every SIMD instruction set of this CPU."""

import golden
import numpy as np
import pytest

STORED = np.load(golden.PATH)
CASES = list(golden.cases())


@pytest.mark.parametrize("name,dtype,kwargs", CASES, ids=[c[0] for c in CASES])
def test_bitwise_as_stored(isa, name, dtype, kwargs):
    images, samples = golden.render_case(dtype, kwargs)
    assert samples == int(STORED[name + ":samples"])
    np.testing.assert_array_equal(images, STORED[name])


def test_the_stored_renders_are_not_blank():
    # A comparison against empty pictures would pass for a renderer that draws nothing.
    for name, _, _ in CASES:
        assert STORED[name][..., 3].max() > 0.2, name
