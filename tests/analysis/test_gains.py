import pytest
from corridornav.analysis import ConfigError, gains_from_dict, gains_to_toml, load_gains
from corridornav.analysis.gains import builtin_gains


def test_paper_values(paper):
    assert (paper.k1, paper.k2, paper.a1, paper.a2, paper.u_d) == (0.8, 0.8, 2.0, 2.0, 0.3)
    assert paper.k > 0 and paper.u_d / paper.k > 0.70  # u = 0 only outside the 1.40 m corridor
    assert "paper" in builtin_gains()


def test_roundtrip(tmp_path, paper):
    p = tmp_path / "g.toml"
    p.write_text(gains_to_toml(paper))
    g = load_gains(p)
    assert g == paper


def _base():
    return {"law": {"k1": 0.8, "k2": 0.8, "a1": 2.0, "a2": 2.0, "k": 0.3, "u_d": 0.3}}


def test_negative_gain_names_field():
    d = _base()
    d["law"]["k1"] = -1.0
    with pytest.raises(ConfigError, match=r"gains\.law\.k1: expected a positive number in rad/s, got -1\.0"):
        gains_from_dict(d)


def test_unknown_key():
    d = _base()
    d["law"]["kk"] = 1
    with pytest.raises(ConfigError, match=r"gains\.law\.kk: unknown key; accepted keys are k1"):
        gains_from_dict(d)


def test_missing_key():
    d = _base()
    del d["law"]["u_d"]
    with pytest.raises(ConfigError, match=r"gains\.law\.u_d: required key is missing"):
        gains_from_dict(d)


def test_inconsistent_b():
    d = _base()
    d["avoidance"] = {"a": 1.0, "d_min": 0.2, "d_max": 1.2, "b": 5.0}
    with pytest.raises(ConfigError, match=r"avoidance\.b: expected a / \(d_max - d_min\)\^2 = 1"):
        gains_from_dict(d)


def test_unknown_name():
    with pytest.raises(ConfigError, match="expected a built-in name"):
        load_gains("no-such-gains")


def test_malformed_toml(tmp_path):
    p = tmp_path / "bad.toml"
    p.write_text("[law\nk1 = ")
    with pytest.raises(ConfigError, match="malformed TOML"):
        load_gains(p)


def test_string_for_number():
    d = _base()
    d["law"]["k2"] = "0.8"
    with pytest.raises(ConfigError, match=r"gains\.law\.k2: expected a positive number in rad/m, got '0\.8'"):
        gains_from_dict(d)
