import math

import pytest

from mlnav.ace.rover import RoverConfigError, load_rover, rover_from_config


def test_derived_side_view_constants_match_the_published_geometry(rover):
    # The side view of the URDF's geometry: phi_M = 41.63°, l_MR = 1.075, l_BM = 0.602,
    # phi_F = 21.82°, l_FB = 1.683, l_DF = 1.083, kappa_d0 = 35.57°.
    assert math.degrees(rover.phi_m) == pytest.approx(41.63, abs=0.01)
    assert rover.l_mr == pytest.approx(1.075, abs=1e-3)
    assert rover.l_bm == pytest.approx(0.602, abs=1e-3)
    assert math.degrees(rover.phi_f) == pytest.approx(21.82, abs=0.01)
    assert rover.l_fb == pytest.approx(1.683, abs=1e-3)
    assert rover.l_df == pytest.approx(1.083, abs=1e-3)
    assert math.degrees(rover.kappa_d0) == pytest.approx(35.57, abs=0.01)
    assert rover.diff_separation == pytest.approx(2 * 0.7996)


def test_limits_loaded_in_radians(rover):
    assert rover.limits.pitch == pytest.approx(math.radians(25))
    assert 0 < rover.limits.min_clearance < rover.belly_height


def _base_cfg():
    from omegaconf import OmegaConf

    from mlnav.ace.rover import CONF_DIR

    return OmegaConf.to_container(OmegaConf.load(CONF_DIR / "rover" / "perseverance.yaml"))


@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda c: c.update(wheel_radius=-0.2), "wheel_radius"),
        (lambda c: c["limits"].update(pitch_deg=95), "limits.pitch_deg"),
        (lambda c: c["limits"].update(min_clearance=0.9), "min_clearance"),
        (lambda c: c["wheels"].update(front=[-2.0, 1.0]), "front > middle > rear"),
        (lambda c: c.pop("limits"), "missing section"),
        (lambda c: c["belly"].update(x_range=[1.0, 0.0]), "belly.x_range"),
        (lambda c: c.update(diff_pivot=[0.3, 0.8]), "diff_pivot"),
    ],
)
def test_bad_rover_config_names_the_problem(mutate, message):
    cfg = _base_cfg()
    mutate(cfg)
    with pytest.raises(RoverConfigError, match=message):
        rover_from_config(cfg)


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(RoverConfigError, match="not found"):
        load_rover(tmp_path / "nope.yaml")
