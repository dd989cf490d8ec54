"""Scenario files: built-ins re-derived from their construction, round trips, validation."""
import copy
import json
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from vsgen.runtime import scenario as sc
from vsgen.runtime.model.camera import project, rotation, rotx, roty, rotz
from vsgen.runtime.model.kinematics import PUMA560, fkine
from vsgen.runtime.model.robots import ARMS
from vsgen.runtime.scenario import ScenarioError

DEG = np.pi / 180
Q_D = np.array([0.25, -0.59, 0.24, -0.29, -1.20, 0.53])
SIGNS = [(-1, -1), (1, -1), (1, 1), (-1, 1)]


def rms(e):
    return float(np.sqrt(np.sum(np.asarray(e) ** 2) / (len(e) // 2)))


def start_error(s):
    return project(s.configuration, s.A_bar, s.R_c, s.p_c, s.x_p, *fkine(s.q0, s.dh))[0] - s.p_d


def s1_input():
    return tomllib.loads(sc.builtin_toml("S1"))


# ------------------------------------------------------------------ built-in scenarios
def test_s1_points_rederive_from_construction():
    s = sc.load("S1")
    R_r, x_r = fkine(Q_D, PUMA560)
    R_c = rotz(90 * DEG)
    np.testing.assert_allclose(s.R_c, R_c, atol=1e-15)
    local = np.array([[sx * 0.05, sy * 0.05, 0.0] for sx, sy in SIGNS]).T
    m = np.array([0, 0, 0.5])[:, None] + rotx(15 * DEG) @ rotz(10 * DEG) @ local
    x_p = R_r @ R_c.T @ m + (x_r - R_r @ s.p_c)[:, None]
    np.testing.assert_allclose(s.x_p, x_p, atol=1e-12)
    notes = [[1.0885, -0.0119, 0.2671], [1.0933, -0.0945, 0.2109],
             [1.1225, -0.0395, 0.1326], [1.1178, 0.0431, 0.1889]]
    np.testing.assert_allclose(s.x_p.T, notes, atol=5e-5)


def test_s1_numbers_from_notes():
    s = sc.load("S1")
    assert s.configuration == "camera_in_hand" and s.n_points == 4
    np.testing.assert_array_equal(s.q_d, Q_D)
    np.testing.assert_allclose(s.q0, Q_D + [0.02, -0.02, 0.02, 0.05, -0.04, 0.25], atol=1e-12)
    np.testing.assert_array_equal(np.round(s.p_d, 1),
                                  [253.1, 147.7, 414.7, 176.0, 383.0, 326.9, 229.2, 301.4])
    assert round(rms(start_error(s)), 1) == 86.8
    np.testing.assert_allclose(s.A_bar, [[800, 0, 320], [0, 800, 240]], atol=1e-12)
    assert (s.width, s.height) == (640, 480)
    c = s.controller
    assert (c.law, c.k, c.alpha, c.epsilon, c.u_max, c.gamma0, c.gamma0_target) == \
        ("adaptive", 1e-4, 11.0, 0.05, 1.0, "group", 0.1)
    assert (s.integrator.method, s.integrator.dt, s.integrator.T) == ("rk4", 1e-3, 10.0)


def test_s1_initial_prediction_error_about_253px():
    s = sc.load("S1")
    R_r, x_r = fkine(s.q0, s.dh)
    p = project(s.configuration, s.A_bar, s.R_c, s.p_c, s.x_p, R_r, x_r)[0]
    p_hat = project(s.configuration, s.A_bar_hat, s.R_c_hat, s.p_c_hat, s.x_p_hat, R_r, x_r)[0]
    assert round(rms(p_hat - p)) == 253


@pytest.mark.parametrize("name", sc.BUILTIN)
def test_estimate_is_built_from_the_stated_errors(name):
    s = sc.load(name)
    A = s.A_bar
    np.testing.assert_allclose(s.A_bar_hat, [[A[0, 0] * 1.25, A[0, 1] * 1.25, A[0, 2] + 20],
                                             [0, A[1, 1] * 0.8, A[1, 2] - 20]], atol=1e-12)
    np.testing.assert_allclose(s.R_c_hat, s.R_c @ rotation([1, 1, 0], 10 * DEG), atol=1e-15)
    np.testing.assert_allclose(s.p_c_hat, s.p_c + [0.03, -0.02, 0.03], atol=1e-15)
    noise = s.x_p_hat - s.x_p - np.array([0.03, 0.02, -0.03])[:, None]
    assert np.all(np.abs(noise) <= 0.01) and np.std(noise) > 1e-3
    other = sc.with_overrides(s, {"estimate.seed": 2})
    assert not np.allclose(other.x_p_hat, s.x_p_hat)
    np.testing.assert_array_equal(sc.load(name).x_p_hat, s.x_p_hat)  # seeded: reproducible


def test_s2_camera_rederives_from_construction():
    s = sc.load("S2")
    assert s.configuration == "fixed_camera"
    R_r, x_r = fkine(Q_D, PUMA560)
    R_cb = R_r @ roty(np.pi) @ rotx(15 * DEG)
    marker_centre = x_r + R_r @ [0, 0, 0.05]
    np.testing.assert_allclose(s.R_c, R_cb.T, atol=1e-15)
    np.testing.assert_allclose(s.p_c, marker_centre - 0.8 * R_cb[:, 2], atol=1e-15)
    np.testing.assert_array_equal(s.x_p.T, [[sx * 0.05, sy * 0.05, 0.05] for sx, sy in SIGNS])
    np.testing.assert_array_equal(s.q_d, Q_D)
    np.testing.assert_allclose(s.q0, Q_D + [0.12, -0.10, 0.10, 0.24, -0.20, 0.50], atol=1e-12)
    z_d = project(s.configuration, s.A_bar, s.R_c, s.p_c, [[0], [0], [0.05]], R_r, x_r)[1]
    np.testing.assert_allclose(z_d, [0.8], atol=1e-12)  # looks back from 0.8 m
    assert round(rms(start_error(s))) == 94
    assert s.controller.k == 1e-3 and s.controller.alpha == 11.0 and s.controller.u_max == 1.0


def test_runtime_modules_do_not_import_symbolic_packages():
    code = ("import sys, vsgen.runtime.scenario, vsgen.runtime.model.camera, vsgen.runtime.model.kinematics;"
            "print(sorted(m for m in ('sympy', 'casadi', 'symengine') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


# ------------------------------------------------------------------ round trips
@pytest.mark.parametrize("name", sc.BUILTIN)
def test_round_trip_dict_and_json(name, tmp_path):
    s = sc.load(name)
    d = s.to_dict()
    assert json.loads(json.dumps(d)) == d
    assert sc.from_dict(d) == s
    f = tmp_path / "resolved.json"
    f.write_text(json.dumps(d, indent=1))
    assert sc.load(f) == s and sc.load(str(f)) == s
    assert sc.from_dict(sc.load(f).to_dict()).to_dict() == d
    assert s != sc.with_overrides(s, {"controller.k": 2e-4})


def test_builtin_toml_parses_back(tmp_path):
    for name in sc.BUILTIN:
        f = tmp_path / f"my_{name}.toml"
        f.write_text(sc.builtin_toml(name.lower()))
        assert sc.load(f) == sc.load(name) == sc.load(name.lower())
    with pytest.raises(ScenarioError) as e:
        sc.builtin_toml("S9")
    assert e.value.field == "file"


def test_arrays_are_read_only():
    s = sc.load("S1")
    with pytest.raises(ValueError):
        s.x_p[0, 0] = 1.0
    with pytest.raises(AttributeError):
        s.name = "x"  # type: ignore[misc]


# ------------------------------------------------------------------ validation
def _set(d, dotted, value):
    *path, key = dotted.split(".")
    for p in path:
        d = d.setdefault(p, {})
    if value is _DEL:
        del d[key]
    else:
        d[key] = value


_DEL = object()
BAD = [
    ({"camera.R_c": [[1, 0, 0], [0, 1, 0], [0, 0, 1.1]]}, "camera.R_c"),
    ({"camera.R_c": [[1, 0, 0], [0, 1, 0], [0, 0, -1]]}, "camera.R_c"),
    ({"estimate.R_c": [[1, 0.1, 0], [0, 1, 0], [0, 0, 1]], "estimate.R_c_axis": _DEL,
      "estimate.R_c_angle_deg": _DEL}, "estimate.R_c"),
    ({"camera.fku": -800.0}, "camera.fku"),
    ({"camera.fkv": 0}, "camera.fkv"),
    ({"camera.u0": float("nan")}, "camera.u0"),
    ({"camera.phi_deg": 180.0}, "camera.phi_deg"),
    ({"camera.width": 640.5}, "camera.width"),
    ({"camera.height": 0}, "camera.height"),
    ({"integrator.dt": 0.0}, "integrator.dt"),
    ({"integrator.dt": -1e-3}, "integrator.dt"),
    ({"integrator.T": float("inf")}, "integrator.T"),
    ({"integrator.method": "rk45"}, "integrator.method"),
    ({"controller.k": 0.0}, "controller.k"),
    ({"controller.k": -1e-4}, "controller.k"),
    ({"controller.k": "1e-4"}, "controller.k"),
    ({"controller.alpha": "fast"}, "controller.alpha"),
    ({"controller.gamma0": -1.0}, "controller.gamma0"),
    ({"controller.u_max": -1.0}, "controller.u_max"),
    ({"controller.epsilon": 0}, "controller.epsilon"),
    ({"controller.ibvs_gain": 0}, "controller.ibvs_gain"),
    ({"controller.sign_guard": 1}, "controller.sign_guard"),
    ({"controller.law": "pid"}, "controller.law"),
    ({"configuration": "eye_to_hand"}, "configuration"),
    ({"robot.name": "kuka"}, "robot.name"),
    ({"robot.dh": {"a": [0] * 6, "d": [0] * 5, "alpha": [0] * 6}}, "robot.dh.d"),
    ({"robot.dh": {"a": [0] * 5, "d": [0] * 5, "alpha": [0] * 5}}, "start.q0"),
    ({"robot.dh": {"a": [0] * 6, "d": [0] * 6}}, "robot.dh.alpha"),
    ({"points.x_p": [[1.1, 0, 0.2], [1.1, 0.1, 0.2], [1.1, 0, 0.3]]}, "points.x_p"),
    ({"points.x_p": [[1.1, 0], [1.1, 0.1], [1.1, 0], [1, 1]]}, "points.x_p"),
    ({"camera.fkuu": 800.0}, "camera.fkuu"),
    ({"controler": {"k": 1.0}}, "controler"),
    ({"controller.gama0": 1.0}, "controller.gama0"),
    ({"estimate.R_c_angle": 10.0}, "estimate.R_c_angle"),
    ({"camera.p_c": [0.02, -0.01]}, "camera.p_c"),
    ({"camera.A_bar": [[800, 0, 320], [0, 800, 240], [0, 0, 1]], "camera.fku": _DEL,
      "camera.fkv": _DEL, "camera.u0": _DEL, "camera.v0": _DEL, "camera.phi_deg": _DEL},
     "camera.A_bar"),
    ({"camera.A_bar": [[800, 0, 320], [0, 800, 240]]}, "camera.A_bar"),  # both forms
    ({"estimate.R_c_axis": _DEL}, "estimate.R_c_axis"),
    ({"estimate.fku_scale": 0.0}, "estimate.fku_scale"),
    ({"estimate.x_p_noise": -0.1}, "estimate.x_p_noise"),
    ({"estimate.x_p": [[1, 0, 0]] * 5, "estimate.x_p_offset": _DEL,
      "estimate.x_p_noise": _DEL, "estimate.seed": _DEL}, "estimate.x_p"),
    ({"start.q0": [0.0] * 5}, "start.q0"),
    ({"start": _DEL}, "start"),
    ({"goal.q_d": _DEL, "goal.p_d": [300.0] * 6}, "goal.p_d"),
    ({"goal.p_d": [300.0] * 8}, "goal.p_d"),  # disagrees with q_d
    ({"goal.q_d": _DEL}, "goal"),
    ({"name": _DEL}, "name"),
]


@pytest.mark.parametrize("changes,field", BAD, ids=[f for _, f in BAD])
def test_bad_input_names_the_field(changes, field):
    d = s1_input()
    for k, v in changes.items():
        _set(d, k, v)
    with pytest.raises(ScenarioError) as e:
        sc.from_input(d)
    assert e.value.field == field, str(e.value)
    assert f"'{field}'" in str(e.value)


def test_error_messages_say_what_is_allowed():
    d = s1_input()
    d["camera"]["fku"] = -800.0
    with pytest.raises(ScenarioError, match=r"scenario field 'camera.fku': must be a positive "
                                            r"number, got -800.0"):
        sc.from_input(d)
    d = s1_input()
    d["camera"]["fkuu"] = 1.0
    with pytest.raises(ScenarioError, match="did you mean 'fku'.*allowed keys in .camera.: fku"):
        sc.from_input(d)
    d = s1_input()
    d["start"]["q0"] = [0.0] * 7
    with pytest.raises(ScenarioError, match="6 numbers .one per joint"):
        sc.from_input(d)


def test_point_behind_the_camera_at_start():
    d = s1_input()
    d["start"]["q0"] = (Q_D + [np.pi, 0, 0, 0, 0, 0]).tolist()  # waist turned: looks away
    with pytest.raises(ScenarioError, match=r"point \d .*behind the camera at q0") as e:
        sc.from_input(d)
    assert e.value.field == "start.q0"


def test_point_outside_the_image_at_start():
    d = s1_input()
    d["start"]["q0"] = (Q_D + [0.2, 0, 0, 0, 0, 0]).tolist()  # waist turned a little
    s = sc.from_input(d, check=False)
    p, z = project(s.configuration, s.A_bar, s.R_c, s.p_c, s.x_p, *fkine(s.q0, s.dh))
    assert np.all(z > 0) and np.any((p < 0) | (p > np.tile([640, 480], 4)))
    msg = r"point \d is outside the 640x480 image at q0: \(u, v\) = "
    with pytest.raises(ScenarioError, match=msg) as e:
        sc.check_start(s)
    assert e.value.field == "start.q0"
    with pytest.raises(ScenarioError):
        sc.from_input(d)


def test_goal_outside_the_image():
    d = s1_input()
    s = sc.load("S1")
    del d["goal"]["q_d"]
    d["goal"]["p_d"] = s.p_d.tolist()
    assert sc.from_input(d).q_d is None
    d["goal"]["p_d"][4] = 700.0
    with pytest.raises(ScenarioError, match="point 3 is outside") as e:
        sc.from_input(d)
    assert e.value.field == "goal"


def test_file_errors(tmp_path):
    with pytest.raises(ScenarioError) as e:
        sc.load(tmp_path / "missing.toml")
    assert e.value.field == "file" and "missing.toml" in str(e.value)
    bad = tmp_path / "broken.toml"
    bad.write_text('name = "x"\n[camera\nfku = 1\n')
    with pytest.raises(ScenarioError) as e:
        sc.load(bad)
    assert e.value.field == "file" and "broken.toml" in str(e.value)
    wrong = tmp_path / "wrong.toml"
    wrong.write_text(sc.builtin_toml("S1").replace("k = 1e-4", "k = -1e-4"))
    with pytest.raises(ScenarioError) as e:
        sc.load(wrong)
    assert e.value.field == "controller.k" and "wrong.toml" in str(e.value)


def test_defaults_for_optional_sections():
    d = s1_input()
    for k in ("controller", "integrator", "estimate", "robot", "description"):
        del d[k]
    del d["camera"]["phi_deg"]
    s = sc.from_input(d)
    assert s.controller == sc.ControllerSettings("adaptive", 1e-4, "auto", 0.05, "group", 0.1,
                                                 None, 1.0, True)
    assert s.integrator == sc.IntegratorSettings("rk4", 1e-3, 10.0)
    assert s.dh == ARMS["puma560"] and s.robot_name == "puma560" and s.description == ""
    assert s.arm is s.dh and s.dh.qlim is not None
    for truth, hat in (("A_bar", "A_bar_hat"), ("R_c", "R_c_hat"), ("p_c", "p_c_hat"),
                       ("x_p", "x_p_hat")):
        np.testing.assert_array_equal(getattr(s, truth), getattr(s, hat))
    np.testing.assert_array_equal(s.p_d, sc.load("S1").p_d)


def test_explicit_dh_and_alternative_forms_match_the_builtin():
    d = s1_input()
    d["robot"] = {"dh": {k: getattr(PUMA560, k).tolist() for k in ("a", "d", "alpha")},
                  "qlim": ARMS["puma560"].qlim.tolist()}
    cam = d["camera"]
    for k in ("fku", "fkv", "u0", "v0", "phi_deg", "R_c"):
        del cam[k]
    cam.update(A_bar=[[800, 0, 320], [0, 800, 240]], R_c_axis=[0, 0, 1], R_c_angle_deg=90)
    s, ref = sc.from_input(d), sc.load("S1")
    assert s.robot_name == "custom" and s.dh == ref.dh
    np.testing.assert_allclose(s.R_c, ref.R_c, atol=1e-15)
    np.testing.assert_allclose(s.p_d, ref.p_d, atol=1e-9)


# ------------------------------------------------------------------ overrides
def test_overrides_by_dotted_name():
    s = sc.load("S1")
    before = copy.deepcopy(s.inputs)
    t = sc.with_overrides(s, {"controller.k": 4e-4, "estimate.R_c_angle_deg": 30,
                              "start.q0.5": 0.6, "estimate.p_c_offset.2": 0.0})
    assert t.controller.k == 4e-4 and s.controller.k == 1e-4 and s.inputs == before
    np.testing.assert_allclose(t.R_c_hat, s.R_c @ rotation([1, 1, 0], 30 * DEG), atol=1e-15)
    assert t.q0[5] == 0.6 and t.q0[0] == s.q0[0]
    np.testing.assert_allclose(t.p_c_hat, s.p_c + [0.03, -0.02, 0.0])
    assert sc.replace(s, controller__k=4e-4).controller.k == 4e-4
    assert sc.with_overrides(s.to_dict(), {"controller.k": 4e-4}).controller.k == 4e-4
    assert sc.with_overrides(s, {"controller.u_max": None}).controller.u_max is None
    assert sc.with_overrides(s, {"controller.alpha": np.float64(12.5)}).controller.alpha == 12.5
    # setting one alternative drops the other form
    e = sc.with_overrides(s, {"estimate.R_c": np.eye(3)})
    np.testing.assert_array_equal(e.R_c_hat, np.eye(3))
    g = sc.with_overrides(s, {"goal.p_d": s.p_d})
    assert g.q_d is None and np.array_equal(g.p_d, s.p_d)
    r = sc.with_overrides(s, {"robot.dh.a.1": 0.44})
    assert r.dh.a[1] == 0.44 and s.dh.a[1] == 0.4318


def test_every_input_field_can_be_overridden_by_its_own_value():
    s = sc.load("S1")

    def leaves(d, prefix=""):
        for k, v in d.items():
            if isinstance(v, dict):
                yield from leaves(v, f"{prefix}{k}.")
            else:
                yield f"{prefix}{k}", v
    names = list(leaves(s.inputs))
    assert len(names) > 30
    for name, value in names:
        assert sc.with_overrides(s, {name: value}) == s, name


@pytest.mark.parametrize("name", ["controller.kk", "contoller.k", "camera.fku.x", "start.q0.6",
                                  "estimate.R_c_axis.9", "points"])
def test_unknown_or_invalid_overrides_fail(name):
    s = sc.load("S1")
    with pytest.raises(ScenarioError) as e:
        sc.with_overrides(s, {name: 1.0})
    assert name.startswith(e.value.field) or e.value.field == name


def test_override_with_bad_value_names_the_field():
    with pytest.raises(ScenarioError) as e:
        sc.with_overrides(sc.load("S2"), {"controller.k": -1.0})
    assert e.value.field == "controller.k"
    with pytest.raises(ScenarioError) as e:
        sc.with_overrides(sc.load("S1"), {"estimate.R_c_angle_deg": "ten"})
    assert e.value.field == "estimate.R_c_angle_deg"


def test_resolved_form_rejects_unknown_keys():
    d = sc.load("S1").to_dict()
    d["truth"]["R_cc"] = d["truth"]["R_c"]
    with pytest.raises(ScenarioError) as e:
        sc.from_dict(d)
    assert e.value.field == "truth.R_cc"
    d = sc.load("S1").to_dict()
    d["extra"] = 1
    with pytest.raises(ScenarioError) as e:
        sc.from_dict(d)
    assert e.value.field == "extra"


def test_resolved_json_with_run_record_loads(tmp_path):
    """A run's scenario.json carries a `run` table (backend, controller); it must load as is."""
    import json

    from vsgen.runtime import scenario as sc
    s1 = sc.load("S1")
    d = s1.to_dict()
    d["run"] = {"backend": "c", "controller": "adaptive"}
    path = tmp_path / "scenario.json"
    path.write_text(json.dumps(d))
    assert sc.load(path) == s1
    d["bogus"] = 1
    path.write_text(json.dumps(d))
    with pytest.raises(sc.ScenarioError) as ei:
        sc.load(path)
    assert ei.value.field == "bogus"
