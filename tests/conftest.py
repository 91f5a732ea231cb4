"""Shared fixtures: one small virtual campaign made once per test session."""

import os

# One BLAS thread per process: the suite runs simulations in parallel processes on 2 cores, and
# BLAS threads fighting over them made the dense reference solve ~20x slower (2.1 s vs 39 s).
# Set before NumPy is imported; worker processes inherit it. Results do not depend on it.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import pytest  # noqa: E402

from shoerig.rig.virtual import DynamicTest, StaticTest, make_campaign, preset  # noqa: E402


def small_config(seed=4):
    """The paper's rig with few, short records: fast to render, still realistic.

    Its dynamic record drops frames (timestamps file) and has an occluder that
    hides the whole marker between 1.00 and 1.10 s.
    """
    return preset("paper", seed=seed).with_(
        static_tests=(StaticTest(110.0, "loading"), StaticTest(130.0, "loading"), StaticTest(130.0, "unloading")),
        static_frames=4,
        dynamic_tests=(DynamicTest("release", 140.0, 130.0, t_change=0.3, duration=1.5, drop_probability=0.1,
                                   occlusions=((1.0, 1.1, -0.03, -0.07, 0.04, 0.06),)),),
        n_calibration=6,
    )


@pytest.fixture(scope="session")
def small_campaign(tmp_path_factory):
    """(config, folder, truth) of a small virtual campaign."""
    out = tmp_path_factory.mktemp("rig") / "camp"
    cfg = small_config()
    truth = make_campaign(cfg, out, progress=False)
    return cfg, out, truth
