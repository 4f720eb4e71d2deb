"""Tests of hipwear.config: schema, defaults (Table 1), presets, merging, overrides, dump/reload,
hashing and the error messages of every file in the malformed corpus.

Everything here is exact (parsing, validation, merging): no tolerances except where a derived
value is a floating-point difference (cup radius − head radius, 1e-12 relative).
"""

from __future__ import annotations

import hashlib
import math
import subprocess
import sys
import tomllib
from pathlib import Path

import pydantic
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hipwear.config import (
    PRESETS,
    ConchoidShape,
    ConfigError,
    ConstantGait,
    CsvGait,
    EllipsoidShape,
    GaussianShape,
    MeasuredShape,
    Scenario,
    dump_scenario,
    load_scenario,
    override_scenario,
    parse_overrides,
    preset,
    save_scenario,
    scenario_from_dict,
    scenario_hash,
)

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
EXAMPLES = ROOT / "examples"
MALFORMED = HERE / "data" / "malformed"
EXPECTED = tomllib.loads((HERE / "data" / "malformed_expected.toml").read_text("utf-8"))


# --------------------------------------------------------------------------------------------
# defaults and presets


def test_defaults_are_table_1_and_design():
    s = Scenario()
    b, m = s.bearing, s.materials
    # Table 1 of the paper
    assert b.head_radius == 0.018 and s.radial_clearance == 25e-6
    assert s.cup_radius == pytest.approx(0.018025, rel=1e-12)
    assert b.inclination_deg == 45.0 and b.inclination == pytest.approx(math.pi / 4, rel=1e-15)
    assert m.head.youngs_modulus == m.cup.youngs_modulus == 210e9
    assert m.head.poisson_ratio == m.cup.poisson_ratio == 0.3
    assert m.cup.thickness == 9.5e-3
    assert len(m.support) == 1
    assert (m.support[0].youngs_modulus, m.support[0].poisson_ratio,
            m.support[0].thickness) == (2.27e9, 0.23, 2e-3)
    assert m.elastic_model == "layered"
    # Eq. 14 (Cross) parameters and the wear law (Eq. 4-6)
    f, w = s.fluid, s.wear
    assert (f.model, f.eta_zero, f.eta_inf, f.alpha, f.beta) == ("cross", 40.0, 0.9e-3, 9.54,
                                                                  0.73)
    assert (w.wear_coefficient, w.exponent, w.roughness, w.lambda_cutoff, w.boundary_film) == (
        2e-17, 2.24, 40e-9, 3.0, 20e-9)
    # DESIGN.md §3.2 ProSim reconstruction
    g = s.gait
    assert g.kind == "prosim" and g.period == 1.0 and g.load_frame == "cup"
    assert (g.fe_mean_deg, g.fe_amplitude_deg, g.ie_amplitude_deg) == (7.5, 22.5, 10.0)
    assert max(g.load_values) == 3000.0
    assert g.load_values[g.load_times.index(0.2)] == 3000.0
    assert g.load_values[g.load_times.index(0.4)] == 3000.0
    assert g.load_values[g.load_times.index(0.3)] == 1800.0
    assert all(v == 300.0 for t, v in zip(g.load_times, g.load_values, strict=True) if t >= 0.6)
    n = s.numerics
    assert (n.n_theta, n.n_phi, n.steps_per_cycle, n.cycles_per_update, n.total_cycles) == (
        256, 256, 100, 25_000, 2_000_000)
    assert n.n_updates == 80


def test_paper_preset_equals_defaults():
    assert preset("paper") == Scenario()


def test_quick_preset_differs_only_in_numerics():
    p = preset("paper").model_dump()
    q = preset("quick").model_dump()
    assert q.pop("numerics") != p.pop("numerics")
    assert p == q
    n = preset("quick").numerics
    assert (n.n_theta, n.n_phi, n.steps_per_cycle) == (48, 48, 32)
    assert n.total_cycles == 2_000_000 and n.n_updates == 80


def test_unknown_preset_lists_the_allowed():
    with pytest.raises(ConfigError) as info:
        preset("papr")
    msg = str(info.value)
    assert "'papr'" in msg and "did you mean 'paper'?" in msg
    for name in PRESETS:
        assert repr(name) in msg
    with pytest.raises(ConfigError, match="allowed"):
        load_scenario(EXAMPLES / "steady.toml", preset="fast")


def test_config_error_is_a_value_error():
    assert issubclass(ConfigError, ValueError)


def test_scenario_is_frozen():
    s = Scenario()
    with pytest.raises(pydantic.ValidationError):
        s.numerics.n_theta = 8  # type: ignore[misc]
    with pytest.raises(pydantic.ValidationError):
        s.bearing = s.bearing  # type: ignore[misc]


# --------------------------------------------------------------------------------------------
# examples and files


@pytest.mark.parametrize("name", ["prosim", "iso14242", "steady", "csv_gait"])
def test_examples_load_cleanly_and_round_trip(name):
    s = load_scenario(EXAMPLES / f"{name}.toml")
    assert scenario_from_dict(tomllib.loads(dump_scenario(s))) == s


@pytest.mark.parametrize("cup, study", [("spherical", "scenario"),
                                        ("preworn", "scenario_preworn")])
def test_first_update_references_are_the_paper_256_scenarios_for_one_update(cup, study):
    ref = EXAMPLES / "reference"
    s = load_scenario(ref / "first-update" / f"{cup}.toml")
    full = load_scenario(ref / "paper-256" / f"{study}.toml")
    assert s.numerics.total_cycles == s.numerics.cycles_per_update == 25_000
    one = override_scenario(full, {"numerics.total_cycles": 25_000, "name": s.name})
    assert one == s


def test_steady_example_is_the_hamrock_dowson_case():
    s = load_scenario(EXAMPLES / "steady.toml")
    g = s.gait
    assert isinstance(g, ConstantGait)
    assert (g.load, g.angular_speed, g.axis) == (3000.0, 1.5, "flexion_extension")
    assert (s.fluid.model, s.fluid.viscosity) == ("newtonian", 0.9e-3)
    assert s.materials.elastic_model == "half_space"


def test_csv_example_resolves_the_file_against_the_config():
    s = load_scenario(EXAMPLES / "csv_gait.toml")
    assert isinstance(s.gait, CsvGait)
    assert Path(s.gait.file) == (EXAMPLES / "gait_example.csv").resolve()
    assert s.gait.period == 1.0  # from the closed table
    assert s.gait.read().time.shape == (21,)


def test_a_csv_gait_s_period_too_long_names_the_file(tmp_path):
    # the period comes from the file's time column: the error says so (not "gait.period")
    lines = []
    for ln in (EXAMPLES / "gait_example.csv").read_text().splitlines():
        if ln and ln[0].isdigit():
            f = ln.split(",")
            f[0] = repr(float(f[0]) * 1000)
            ln = ",".join(f)
        lines.append(ln)
    (tmp_path / "long.csv").write_text("\n".join(lines) + "\n")
    cfg = tmp_path / "long.toml"
    cfg.write_text('[gait]\nkind = "csv"\nfile = "long.csv"\n')
    with pytest.raises(ConfigError, match=r"gait\.file = .*long\.csv'?: its time column spans "
                       r"1000\.0 s \(the period\); allowed: at most 100"):
        load_scenario(cfg)


def test_empty_file_means_defaults(tmp_path):
    p = tmp_path / "empty.toml"
    p.write_text("")
    assert load_scenario(p) == Scenario()
    p.write_text("# only a comment\n\n")
    assert load_scenario(p, preset="quick") == preset("quick")


def test_missing_config_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_scenario(tmp_path / "nope.toml")
    with pytest.raises(ConfigError, match="is a directory"):
        load_scenario(tmp_path)


def test_relative_files_resolve_against_config_dir_and_reload_anywhere(tmp_path, monkeypatch):
    sub = tmp_path / "cfg"
    (sub / "data").mkdir(parents=True)
    (sub / "data" / "g.csv").write_text((EXAMPLES / "gait_example.csv").read_text())
    (sub / "data" / "m.csv").write_text(
        "theta_deg, phi_deg, departure_m\n"
        "80, 120, 0.0\n80, 150, 1e-7\n100, 120, 2e-7\n100, 150, 1e-6\n")
    cfg = sub / "run.toml"
    cfg.write_text('[gait]\nkind = "csv"\nfile = "data/g.csv"\n'
                   '[bearing.cup_shape]\nkind = "measured"\nfile = "data/m.csv"\n')
    monkeypatch.chdir(tmp_path)  # a different working directory
    s = load_scenario(cfg)
    assert Path(s.gait.file) == (sub / "data" / "g.csv").resolve()
    shape = s.bearing.cup_shape
    assert isinstance(shape, MeasuredShape)
    assert Path(shape.file) == (sub / "data" / "m.csv").resolve()
    assert shape.read().departure.shape == (2, 2)
    other = tmp_path / "elsewhere"
    other.mkdir()
    save_scenario(s, other / "saved.toml")
    assert load_scenario(other / "saved.toml") == s


def test_scenario_from_dict_uses_base_dir(tmp_path):
    (tmp_path / "g.csv").write_text((EXAMPLES / "gait_example.csv").read_text())
    s = scenario_from_dict({"gait": {"kind": "csv", "file": "g.csv"}}, base_dir=tmp_path)
    assert Path(s.gait.file) == (tmp_path / "g.csv").resolve()
    with pytest.raises(ConfigError, match="gait.file"):
        scenario_from_dict({"gait": {"kind": "csv", "file": "g.csv"}}, base_dir=ROOT)


def test_bad_data_file_fails_at_load_time(tmp_path):
    (tmp_path / "g.csv").write_text("time_s, load_x_N\n0, 1\n")
    (tmp_path / "c.toml").write_text('[gait]\nkind = "csv"\nfile = "g.csv"\n')
    with pytest.raises(ConfigError) as info:
        load_scenario(tmp_path / "c.toml")
    msg = str(info.value)
    assert "gait.file = 'g.csv'" in msg and "lacks column(s)" in msg and "line 1" in msg


# --------------------------------------------------------------------------------------------
# bearing and derived values


def test_cup_radius_instead_of_clearance():
    s = scenario_from_dict({"bearing": {"head_radius": 0.014, "cup_radius": 0.01405}})
    assert s.bearing.radial_clearance is None
    assert s.cup_radius == 0.01405
    assert s.radial_clearance == pytest.approx(50e-6, rel=1e-9)  # 0.01405 - 0.014 in floats
    assert scenario_from_dict(tomllib.loads(dump_scenario(s))) == s


def test_resolved_cup_shapes_fill_defaults():
    s = scenario_from_dict({"bearing": {"inclination_deg": 40.0,
                                        "cup_shape": {"kind": "gaussian"}}})
    g = s.bearing.resolved_cup_shape()
    assert isinstance(g, GaussianShape)
    assert (g.depth, g.sigma_deg, g.theta0_deg, g.phi0_deg) == (1.25e-6, 15.0, 90.0, 130.0)
    assert s.bearing.cup_shape.phi0_deg is None  # the stored value stays "default"

    e = scenario_from_dict({"bearing": {"cup_shape": {"kind": "ellipsoid",
                                                      "radius_x": 0.0181}}})
    r = e.bearing.resolved_cup_shape()
    assert isinstance(r, EllipsoidShape)
    assert (r.radius_x, r.radius_y, r.radius_z) == (0.0181, e.cup_radius, e.cup_radius)

    c = scenario_from_dict({"bearing": {"cup_shape": {"kind": "conchoid", "b": 10e-6}}})
    k = c.bearing.resolved_cup_shape()
    assert isinstance(k, ConchoidShape)
    assert k.a == pytest.approx(c.cup_radius - 10e-6, rel=1e-15)


def test_conchoid_must_clear_the_head():
    # r = a + b cos(psi) between a (rim) and a + b (dome); a = R_c - b by default
    with pytest.raises(ConfigError, match=r"bearing\.cup_shape\.b = 3e-05"):
        scenario_from_dict({"bearing": {"cup_shape": {"kind": "conchoid", "b": 30e-6}}})


def test_update_schedule_allows_a_partial_last_update():
    s = scenario_from_dict({"numerics": {"cycles_per_update": 300_000,
                                         "total_cycles": 2_000_000}})
    assert s.numerics.update_cycles == (300_000,) * 6 + (200_000,)
    assert sum(s.numerics.update_cycles) == 2_000_000


def test_integral_floats_are_integers():
    s = scenario_from_dict({"numerics": {"total_cycles": 2e6}})
    assert s.numerics.total_cycles == 2_000_000 and type(s.numerics.total_cycles) is int


# --------------------------------------------------------------------------------------------
# merging and overrides


def test_preset_then_file_then_overrides(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[numerics]\nn_theta = 128\n")
    s = load_scenario(p, preset="quick", overrides={"numerics.n_phi": 96})
    n = s.numerics
    assert (n.n_theta, n.n_phi, n.steps_per_cycle) == (128, 96, 32)


def test_merge_replaces_a_table_whose_kind_changes(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text('[gait]\nkind = "constant"\n[bearing.cup_shape]\nkind = "gaussian"\n')
    s = load_scenario(p, preset="paper")
    assert isinstance(s.gait, ConstantGait)
    assert isinstance(s.bearing.cup_shape, GaussianShape)
    s2 = load_scenario(p, overrides={"gait.kind": "prosim"})
    assert s2.gait.kind == "prosim"


def test_merge_cup_radius_replaces_an_inherited_clearance(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("[bearing]\ncup_radius = 0.01805\n")
    s = load_scenario(p, preset="paper")
    assert s.bearing.radial_clearance is None and s.cup_radius == 0.01805
    s2 = load_scenario(p, overrides={"bearing.radial_clearance": 10e-6})
    assert s2.bearing.cup_radius is None and s2.radial_clearance == 10e-6


def test_overrides_with_list_index_and_nested_mappings(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("")
    s = load_scenario(p, preset="paper", overrides={
        "materials.support[0].thickness": 3e-3,
        "fluid": {"model": "newtonian"},
    })
    assert s.materials.support[0].thickness == 3e-3
    assert s.fluid.model == "newtonian"


def test_override_errors_are_config_errors(tmp_path):
    p = tmp_path / "c.toml"
    p.write_text("")
    with pytest.raises(ConfigError, match=r"numerics\.n_thta .*did you mean 'n_theta'"):
        load_scenario(p, overrides={"numerics.n_thta": 64})
    with pytest.raises(ConfigError, match=r"no element \[3\]"):
        load_scenario(p, preset="paper", overrides={"materials.support[3].thickness": 1e-3})
    with pytest.raises(ConfigError, match=r"numerics\.n_theta = \{'x': 1\}: an integer"):
        load_scenario(p, preset="paper", overrides={"numerics.n_theta.x": 1})
    with pytest.raises(ConfigError, match="inside a value"):
        load_scenario(p, preset="paper", overrides={"materials.support[0].thickness.x": 1})
    with pytest.raises(ConfigError, match="empty component"):
        load_scenario(p, overrides={"numerics..n_theta": 1})


def test_overrides_of_one_table_meet_the_file_rules_together():
    base = preset("quick")
    # clearance and cup radius together are an error, as in a file (not the last one wins)
    with pytest.raises(ConfigError, match="radial_clearance or bearing.cup_radius, not both"):
        override_scenario(base, {"bearing.radial_clearance": 20e-6, "bearing.cup_radius": 0.0183})
    # either alone replaces the other
    s = override_scenario(base, {"bearing.cup_radius": 0.0183})
    assert s.bearing.radial_clearance is None and s.bearing.cup_radius == 0.0183
    # a table given as a value and a key inside it: neither silently wins, in either order
    for over in ({"numerics": 1, "numerics.max_cycles": 5},
                 {"numerics.max_cycles": 5, "numerics": 1},
                 {"bearing.cup_shape": {"kind": "sphere"}, "bearing.cup_shape.kind": "sphere"}):
        with pytest.raises(ConfigError, match="one sets .* as a whole and the other a key"):
            override_scenario(base, over)
    # keys of one table merge with what the base has
    s = override_scenario(base, {"numerics.n_theta": 32, "numerics.n_phi": 40})
    assert (s.numerics.n_theta, s.numerics.n_phi) == (32, 40)
    assert s.numerics.steps_per_cycle == base.numerics.steps_per_cycle


def test_parse_overrides_reads_toml_values():
    o = parse_overrides(["numerics.n_theta=64", "bearing.radial_clearance = 2.5e-5",
                         "gait.kind=constant", 'name="x y"', "gait.load_times=[0.0, 0.5, 0.7]",
                         "materials.elastic_model=half_space"])
    assert o == {"numerics.n_theta": 64, "bearing.radial_clearance": 2.5e-5,
                 "gait.kind": "constant", "name": "x y", "gait.load_times": [0.0, 0.5, 0.7],
                 "materials.elastic_model": "half_space"}
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        parse_overrides(["numerics.n_theta"])


def test_override_scenario_revalidates():
    s = override_scenario(preset("paper"), {"numerics.n_theta": 32, "gait.kind": "constant"})
    assert s.numerics.n_theta == 32 and isinstance(s.gait, ConstantGait)
    with pytest.raises(ConfigError, match="numerics.n_theta = 4"):
        override_scenario(s, {"numerics.n_theta": 4})


# --------------------------------------------------------------------------------------------
# dump / reload / hash


@pytest.mark.parametrize("name", PRESETS)
def test_presets_round_trip(name, tmp_path):
    s = preset(name)
    save_scenario(s, tmp_path / "s.toml")
    assert load_scenario(tmp_path / "s.toml") == s
    assert scenario_hash(load_scenario(tmp_path / "s.toml")) == scenario_hash(s)


def test_a_scenario_file_is_replaced_whole_or_not_at_all(tmp_path, monkeypatch):
    # an empty scenario.toml would load as the paper preset: a write stopped half-way keeps
    # the file it replaces
    import os

    path = tmp_path / "scenario.toml"
    save_scenario(preset("quick"), path)
    before = path.read_bytes()

    def boom(*a, **k):
        raise KeyboardInterrupt("killed mid-write")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(KeyboardInterrupt):
        save_scenario(preset("paper"), path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["scenario.toml"]  # no temporary left


_pos = dict(allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(
    head=st.floats(min_value=1e-3, max_value=0.1, **_pos),
    clearance=st.floats(min_value=1e-6, max_value=1e-3, **_pos),
    incl=st.floats(min_value=0.0, max_value=90.0, **_pos),
    modulus=st.floats(min_value=1e6, max_value=2e12, **_pos),
    nu=st.floats(min_value=0.0, max_value=0.4999, **_pos),
    viscosity=st.floats(min_value=1e-6, max_value=1e3, exclude_min=False, **_pos),
    kw=st.floats(min_value=0.0, max_value=1e-12, **_pos),
    depth=st.floats(min_value=0.0, max_value=50e-6, **_pos),
    n_theta=st.integers(min_value=8, max_value=1024),
    total=st.integers(min_value=25_000, max_value=10**9),
    name=st.none() | st.text(max_size=30),
)
def test_dump_reload_is_exact(head, clearance, incl, modulus, nu, viscosity, kw, depth,
                              n_theta, total, name):
    data = {
        "bearing": {"head_radius": head, "radial_clearance": clearance,
                    "inclination_deg": incl,
                    "cup_shape": {"kind": "gaussian", "depth": depth}},
        "materials": {"cup": {"youngs_modulus": modulus, "poisson_ratio": nu}},
        "fluid": {"model": "newtonian", "viscosity": viscosity},
        "wear": {"wear_coefficient": kw, "boundary_film": min(20e-9, clearance / 2)},
        "numerics": {"n_theta": n_theta, "total_cycles": total},
    }
    if name is not None:
        data["name"] = name
    s = scenario_from_dict(data)
    text = dump_scenario(s)
    r = scenario_from_dict(tomllib.loads(text))
    assert r == s
    assert dump_scenario(r) == text
    assert scenario_hash(r) == scenario_hash(s)


def test_hash_is_sha256_of_the_dump_and_sensitive():
    s = preset("paper")
    h = scenario_hash(s)
    assert h == hashlib.sha256(dump_scenario(s).encode()).hexdigest()
    assert len(h) == 64 and int(h, 16) >= 0
    assert scenario_hash(override_scenario(s, {"numerics.n_theta": 255})) != h
    assert scenario_hash(override_scenario(s, {"wear.roughness": 40.000000001e-9})) != h
    assert scenario_hash(Scenario()) == h


def test_hash_follows_the_contents_of_data_files(tmp_path):
    # a gait CSV or a measured-map CSV edited in place must change the key of reused runs
    (tmp_path / "g.csv").write_text((EXAMPLES / "gait_example.csv").read_text())
    (tmp_path / "m.csv").write_text(
        "theta_deg, phi_deg, departure_m\n"
        "80, 120, 0.0\n80, 150, 1e-7\n100, 120, 2e-7\n100, 150, 1e-6\n")
    cfg = tmp_path / "run.toml"
    cfg.write_text('[gait]\nkind = "csv"\nfile = "g.csv"\n'
                   '[bearing.cup_shape]\nkind = "measured"\nfile = "m.csv"\n')
    s = load_scenario(cfg)
    h = scenario_hash(s)
    assert h != hashlib.sha256(dump_scenario(s).encode()).hexdigest()
    assert scenario_hash(load_scenario(cfg)) == h  # same files, same hash
    (tmp_path / "m.csv").write_text(
        "theta_deg, phi_deg, departure_m\n"
        "80, 120, 0.0\n80, 150, 1e-7\n100, 120, 2e-7\n100, 150, 2e-6\n")
    h_map = scenario_hash(s)
    assert h_map != h
    text = (tmp_path / "g.csv").read_text()
    (tmp_path / "g.csv").write_text(text)  # rewritten, the same bytes
    assert scenario_hash(s) == h_map
    lines = text.splitlines()
    lines[-1] = lines[-1] + "0"  # one more digit in the last value
    (tmp_path / "g.csv").write_text("\n".join(lines) + "\n")
    assert scenario_hash(s) not in (h, h_map)
    (tmp_path / "g.csv").unlink()
    assert scenario_hash(s) not in (h, h_map)  # a missing file hashes, as missing


def test_hash_is_stable_across_processes():
    code = ("from hipwear.config import preset, scenario_hash; "
            "print(scenario_hash(preset('quick')))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, env={"PYTHONHASHSEED": "12345", "PATH": ""})
    assert out.stdout.strip() == scenario_hash(preset("quick"))


def test_dump_never_writes_none_and_is_valid_toml():
    s = scenario_from_dict({"bearing": {"cup_shape": {"kind": "gaussian"}}})
    text = dump_scenario(s)
    data = tomllib.loads(text)
    assert "phi0_deg" not in data["bearing"]["cup_shape"]
    assert "cup_radius" not in data["bearing"]
    with pytest.raises(ConfigError):
        dump_scenario({"not": "a scenario"})  # type: ignore[arg-type]


# --------------------------------------------------------------------------------------------
# the malformed corpus, through the public loader

_CORPUS = sorted(p.name for p in MALFORMED.iterdir())


def test_corpus_is_complete():
    assert len(_CORPUS) >= 30
    assert set(_CORPUS) == set(EXPECTED), "every corpus file needs expected message fragments"
    kinds = {Path(n).suffix for n in _CORPUS}
    assert kinds == {".toml", ".csv"}


def _config_for(name: str, tmp_path: Path) -> Path:
    path = MALFORMED / name
    if path.suffix == ".toml":
        return path
    cfg = tmp_path / "uses_csv.toml"
    target = str(path).replace("\\", "/")
    if name.startswith("gait_"):
        cfg.write_text(f'[gait]\nkind = "csv"\nfile = "{target}"\n')
    else:
        cfg.write_text(f'[bearing.cup_shape]\nkind = "measured"\nfile = "{target}"\n')
    return cfg


@pytest.mark.parametrize("name", _CORPUS)
def test_malformed_input_is_rejected_cleanly(name, tmp_path):
    cfg = _config_for(name, tmp_path)
    try:
        load_scenario(cfg)
    except ConfigError as exc:
        msg = str(exc)
    except Exception as exc:  # any other exception is a failure of the loader
        pytest.fail(f"{name}: {type(exc).__name__} instead of ConfigError: {exc}")
    else:
        pytest.fail(f"{name} was accepted")
    for fragment in EXPECTED[name]:
        assert fragment in msg, f"{fragment!r} not in {msg!r}"
    for noise in ("pydantic", "https://", "Traceback", "Input should", "Value error,",
                  "np.float64"):
        assert noise not in msg, f"{noise!r} in {msg!r}"
    if cfg != MALFORMED / name:  # a CSV: the config field and the file are both named
        field = "gait.file" if name.startswith("gait_") else "bearing.cup_shape.file"
        assert field in msg and name in msg
    elif "not valid" not in msg:  # a schema error: '<dotted.field> = <value>: <allowed>'
        assert " = " in msg or ": missing" in msg


def test_couette_scheme_defaults_to_second_order_and_reaches_the_solver():
    from hipwear.model import solver_settings

    assert Scenario().numerics.couette_scheme == 2
    assert preset("paper").numerics.couette_scheme == 2
    s = scenario_from_dict({"numerics": {"couette_scheme": 1}})
    assert solver_settings(s).couette_scheme == 1
    assert solver_settings(Scenario()).couette_scheme == 2
    with pytest.raises(ConfigError, match=r"numerics\.couette_scheme = 3: .*\(1 or 2\)"):
        scenario_from_dict({"numerics": {"couette_scheme": 3}})


def test_local_newton_is_on_by_default_reaches_the_solver_and_must_be_a_boolean():
    from hipwear.model import solver_settings

    assert solver_settings(Scenario()).local_threshold > 0
    assert solver_settings(preset("paper")).local_threshold > 0
    assert solver_settings(preset("quick")).local_threshold == 0.0  # 48²: no gain there
    off = scenario_from_dict({"numerics": {"local_newton": False}})
    assert solver_settings(off).local_threshold == 0.0
    for bad in (1, "yes", 0.5):
        with pytest.raises(ConfigError, match=r"numerics\.local_newton = .*true or false"):
            scenario_from_dict({"numerics": {"local_newton": bad}})


def test_reference_outputs_pin_the_scheme_they_were_computed_with():
    # every reference made before session 13 used the first-order scheme; their configs say so,
    # so that they still reproduce with the second-order default
    ref = EXAMPLES / "reference"
    for f in ("paper-numerics-64/config.toml", "paper-numerics-128/config.toml",
              "paper-256/scenario.toml", "paper-256/scenario_preworn.toml",
              "first-update/spherical.toml", "first-update/preworn.toml"):
        assert load_scenario(ref / f).numerics.couette_scheme == 1, f
