"""State layouts: the slices cover the vector without overlap and match the labels."""
import numpy as np
import pytest

from ebm.states import GM_QUANTITIES, PAPER_VANES, S, StateLayout, TruthLayout


def _indices(layout, sl):
    return list(range(layout.n))[sl] if isinstance(sl, slice) else [sl]


def test_paper_layout_has_38_states_in_the_paper_order():
    """The paper's sensors give 38 states named as DESIGN.md lists them."""
    expected = (
        "u v w p q r q0 q1 q2 q3 z "
        "X X_dot X_ddot Y Y_dot Y_ddot Z Z_dot Z_ddot L L_dot L_ddot M M_dot M_ddot N N_dot N_ddot "
        "b_p b_q b_r alpha_r_scale alpha_r_bias alpha_l_scale alpha_l_bias beta_r_scale beta_r_bias"
    ).split()
    assert S.n == 38
    assert list(S.names) == expected


@pytest.mark.parametrize("vanes", [PAPER_VANES, ("alpha_boom", "beta_boom"), ("alpha_a", "alpha_b", "alpha_c", "beta_a")])
def test_blocks_partition_the_vector(vanes):
    """VEL, RATES, QUAT, z, GM, GYRO_BIAS, VANE_CAL, EXTRA cover every index exactly once."""
    layout = StateLayout(vanes=vanes, extra=("lag",))
    blocks = [layout.VEL, layout.RATES, layout.QUAT, layout.ZPOS, layout.GM, layout.GYRO_BIAS, layout.VANE_CAL, layout.EXTRA]
    covered = sorted(i for b in blocks for i in _indices(layout, b))
    assert covered == list(range(layout.n))
    assert layout.n == 32 + 2 * len(vanes) + 1


def test_slices_match_labels():
    """Every named slice and index points at the states its name says."""
    names = np.array(S.names)
    assert list(names[S.VEL]) == ["u", "v", "w"]
    assert list(names[S.RATES]) == ["p", "q", "r"]
    assert list(names[S.QUAT]) == ["q0", "q1", "q2", "q3"]
    assert names[S.ZPOS] == "z"
    assert list(names[S.FM]) == list(GM_QUANTITIES)
    assert list(names[S.FORCES]) == ["X", "Y", "Z"]
    assert list(names[S.MOMENTS]) == ["L", "M", "N"]
    assert list(names[S.GYRO_BIAS]) == ["b_p", "b_q", "b_r"]
    for q in GM_QUANTITIES:
        assert list(names[S.gm_block(q)]) == [q, f"{q}_dot", f"{q}_ddot"]
    singles = {"IU": "u", "IV": "v", "IW": "w", "IP": "p", "IQ": "q", "IR": "r", "IQ0": "q0", "IQ3": "q3",
               "IX": "X", "IY": "Y", "IZ": "Z", "IL": "L", "IM": "M", "IN": "N"}
    for attr, label in singles.items():
        assert names[getattr(S, attr)] == label
    assert names[S.vane_scale("alpha_l")] == "alpha_l_scale"
    assert names[S.vane_bias("beta_r")] == "beta_r_bias"


def test_extend_appends_named_states():
    """An augmented layout keeps the base indices and appends its states."""
    aug = S.extend(["x_sep", "tau"])
    assert aug.n == 40 and aug.names[:38] == S.names
    assert aug.index("tau") == 39 and list(np.array(aug.names)[aug.EXTRA]) == ["x_sep", "tau"]


def test_unknown_and_duplicate_names_are_refused():
    """Asking for a state that does not exist, or naming one twice, is an error that says so."""
    with pytest.raises(KeyError, match="no state named 'nope'"):
        S.index("nope")
    with pytest.raises(ValueError, match="duplicate"):
        S.extend(["u"])
    with pytest.raises(ValueError, match="duplicate vane"):
        StateLayout(vanes=("alpha_r", "alpha_r"))


def test_truth_layout_partitions_its_vector():
    """The simulator's layout: rigid body, position, one actuator per control, effect states."""
    t = TruthLayout(controls=("de", "da", "dr", "dsp"), extra=("separation-lag.x",))
    names = np.array(t.names)
    assert list(names[t.VEL]) == ["u", "v", "w"] and list(names[t.POS]) == ["north", "east", "down"]
    assert names[t.IDOWN] == "down"
    assert list(names[t.ACT]) == ["act_de", "act_da", "act_dr", "act_dsp"]
    assert names[t.control_index("dsp")] == "act_dsp"
    assert list(names[t.EXTRA]) == ["separation-lag.x"] and t.n == 18


def test_further_sensor_calibrations_extend_the_calibrations():
    """Sensor calibrations sit after the vanes' in CAL (in the fixed order of SENSOR_CALIBRATIONS), before any
    augmented states, with their units; unknown ones are refused."""
    from ebm.states import SENSOR_CALIBRATIONS, state_unit

    L = StateLayout(sensor_cal=("V_scale", "az_bias"), extra=("lag",))
    assert L.sensor_cal == ("az_bias", "V_scale") and L.n == 38 + 2 + 1
    assert L.names[L.SENSOR_CAL] == ("az_bias", "V_scale") and L.names[L.EXTRA] == ("lag",)
    assert L.names[L.CAL][-2:] == ("az_bias", "V_scale") and L.CAL.stop == L.EXTRA.start
    assert L.calibration_of("az", "bias") == L.index("az_bias") and L.calibration_of("ax", "bias") == -1
    assert L.extend(["more"]).sensor_cal == L.sensor_cal
    assert state_unit("az_bias") == "m/s^2" and state_unit("V_scale") == "-" and state_unit("theta_bias") == "rad"
    assert "p_scale" not in SENSOR_CALIBRATIONS and "psi_bias" not in SENSOR_CALIBRATIONS and "h_bias" not in SENSOR_CALIBRATIONS
    with pytest.raises(ValueError, match="unknown sensor calibrations"):
        StateLayout(sensor_cal=("p_scale",))
