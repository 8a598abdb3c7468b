"""The design bundle: written atomically, read back, and simulated at any pressure."""

import json

import numpy as np
import pytest

from pneu_ros.errors import InputError
from pneu_ros.mesh import read_surface, read_tet_mesh
from pneu_ros.optimize import load_design_bundle, solve_bundle_shapes, volume_pressure_curve


@pytest.fixture(scope="module")
def bundle_dir(known_design_bundle):
    return known_design_bundle


def test_design_json_has_the_keys_the_nodes_read(bundle_dir) -> None:
    out, problem, result = bundle_dir
    data = json.loads((out / "design.json").read_text())
    assert data["chamber_names"] == ["chamber_0"] and data["target_names"] == ["inflated"]
    assert np.allclose(data["pressures"], result.pressures)
    assert len(data["pressures"]) == 1 and len(data["pressures"][0]) == 1
    assert len(data["beta"]) == problem.materials.n_groups == len(data["youngs_modulus"])
    table = data["table1"]
    assert set(table) == {"n_vert", "n_tet", "n_bvert", "n_target", "n_chamber", "n_var_mat", "n_iteration",
                          "seconds", "hausdorff"}
    assert table["n_tet"] == problem.mesh.n_tets and table["n_bvert"] == problem.n_outer
    assert table["hausdorff"] == pytest.approx(list(result.hausdorff))
    assert data["timings"]["chambers"] == 1.0 and data["timings"]["optimization"] > 0
    log = json.loads((out / "optimization_log.json").read_text())
    assert [e["iteration"] for e in log] == list(range(len(log)))
    assert {"objective", "hausdorff", "step"} <= set(log[-1])


def test_files_are_readable_and_in_mm(bundle_dir) -> None:
    out, problem, result = bundle_dir
    v, f = read_surface(out / "simulated_inflated.obj", units="mm")
    np.testing.assert_allclose(v, result.outer_positions[0], atol=1e-9)
    import meshio

    vtu = meshio.read(out / "design_mesh.vtu")
    moduli = np.concatenate([block for block in vtu.cell_data["youngs_modulus"]])
    np.testing.assert_allclose(moduli, result.tet_modulus)
    assert read_tet_mesh(out / "design_mesh.vtu").n_tets == problem.mesh.n_tets
    assert (out / "error_heatmap.png").stat().st_size > 10000


def test_the_targets_are_stored_and_read_back(bundle_dir) -> None:
    out, problem, _ = bundle_dir
    with np.load(out / "simulation.npz") as data:
        np.testing.assert_array_equal(data["targets_0"], problem.targets[0])
    bundle = load_design_bundle(out)
    assert len(bundle.targets) == 1
    np.testing.assert_array_equal(bundle.targets[0], problem.targets[0])


def test_simulating_the_bundle_reproduces_the_design(bundle_dir) -> None:
    out, problem, result = bundle_dir
    bundle = load_design_bundle(out)
    assert bundle.mesh.n_tets == problem.mesh.n_tets and bundle.n_outer == problem.n_outer
    outer, volumes, converged = solve_bundle_shapes(bundle, bundle.pressures[0])
    assert converged
    np.testing.assert_allclose(outer, result.outer_positions[0], atol=1e-9)
    rest_volume = solve_bundle_shapes(bundle, [0.0])[1][0]
    assert volumes[0] > rest_volume
    curve = volume_pressure_curve(bundle, "chamber_0", [0.0, 5e4, 1e5, 2e5])
    assert curve[0] == pytest.approx(rest_volume)
    assert np.all(np.diff(curve) > 0)


def test_bad_bundle_requests_are_input_errors(bundle_dir, tmp_path) -> None:
    out, _, _ = bundle_dir
    with pytest.raises(InputError, match="no such file"):
        load_design_bundle(tmp_path)
    bundle = load_design_bundle(out)
    with pytest.raises(InputError, match="2 values for 1 chambers"):
        solve_bundle_shapes(bundle, [1.0, 2.0])
    with pytest.raises(InputError, match="not one of"):
        volume_pressure_curve(bundle, "chamber_9", [1.0])


def test_volume_curve_approaches_a_failed_pressure_in_substeps_then_stops(bundle_dir, monkeypatch) -> None:
    """A stand-in solver that converges only on steps of at most 60 kPa from its warm start."""
    import types

    from pneu_ros.optimize import bundle as bundle_module

    calls = []

    from pneu_ros.fem.linear_solvers import NotPositiveDefiniteError

    class StepLimitedSolver:
        def chamber_volumes(self, x):
            return np.array([1.0])

        def pressure_tangent(self, x, pressures, direction):
            raise NotPositiveDefiniteError("no tangent: every solve warm-starts from the last state")

        def solve(self, p, x0, params):
            start = float(x0[0]) if x0.shape == (1,) else 0.0  # (1,): its own state; else the rest shape
            calls.append(float(p[0]))
            ok = p[0] - start <= 60e3 and p[0] <= 250e3  # no equilibrium above 250 kPa
            return types.SimpleNamespace(converged=ok, x=np.array([p[0]]), chamber_volumes=np.array([1.0 + p[0] / 1e5]))

    monkeypatch.setattr(bundle_module, "_bundle_solver", lambda bundle: StepLimitedSolver())
    bundle = load_design_bundle(bundle_dir[0])
    curve = volume_pressure_curve(bundle, 0, [0.0, 50e3, 200e3, 400e3, 600e3])
    # 200 kPa: the direct 150 kPa step fails, three 50 kPa steps get there; 400 kPa fails even in
    # three steps, and 600 kPa is not tried.
    np.testing.assert_allclose(curve[:3], [1.0, 1.5, 3.0])
    assert np.isnan(curve[3:]).all()
    assert calls == [50e3, 200e3, 100e3, 150e3, 200e3, 400e3, 200e3 + 200e3 / 3]


def test_simulation_starts_from_the_known_state_nearest_in_pressure(bundle_dir, monkeypatch) -> None:
    """A designed pressure starts from the stored equilibrium (from rest Newton may fail at large
    pressures, after its whole budget); a small one from rest; a failed start tries the other."""
    from pneu_ros.optimize import bundle as bundle_module

    bundle = load_design_bundle(bundle_dir[0])
    real = bundle_module._bundle_solver(bundle)
    starts = []

    class Recording:
        def __getattr__(self, name):
            return getattr(real, name)

        def solve(self, p, x0, params):
            starts.append("rest" if x0 is None else "equilibrium")
            return real.solve(p, x0, params)

    monkeypatch.setattr(bundle_module, "_bundle_solver", lambda _bundle, _element=None: Recording())
    design = bundle.pressures[0]
    assert solve_bundle_shapes(bundle, design)[2] and starts == ["equilibrium"]
    starts.clear()
    assert solve_bundle_shapes(bundle, 0.1 * design)[2] and starts == ["rest"]


def test_headlines_name_the_targets_the_supply_holds_back() -> None:
    from pneu_ros.optimize.bundle import design_headlines

    content = {"pressures": [[200e3, 10e3], [50e3, 0.0]], "target_names": ["bend", "twist"],
               "optimization": {"max_pressure": 200e3}}
    lines = design_headlines(content)
    assert lines[0] == "supply: highest pressure 200.0 kPa gauge, within the supply 200.0 kPa"
    assert lines[1].startswith("supply: bend ask(s) for the whole supply") and "twist" not in lines[1]
    content["pressures"] = [[150e3, 10e3], [50e3, 0.0]]
    assert len(design_headlines(content)) == 1
    content["optimization"] = {"max_pressure": 0.0}
    assert design_headlines(content) == ["supply: highest pressure 150.0 kPa gauge, no supply bound "
                                         "(optimize.max_pressure 0)"]


def test_headlines_name_a_target_left_at_the_rest_shape() -> None:
    from pneu_ros.optimize.bundle import design_headlines

    # The user corpus's starfish with two arms: the paper's stiff start never inflated arm-1.
    content = {"pressures": [[0.0, 0.0], [0.0, 121e3]], "target_names": ["arm-1", "arm-2"],
               "optimization": {"max_pressure": 0.0}}
    lines = design_headlines(content)
    assert lines[1].startswith("pressure: arm-1 kept every chamber at 0 Pa gauge, so it stays at the rest shape")
    assert "arm-2" not in lines[1] and "optimize.initial_beta" in lines[1]
    content["pressures"] = [[1e3, 0.0], [0.0, 121e3]]
    assert len(design_headlines(content)) == 1


def test_headlines_say_when_the_strength_limit_holds_the_design_back() -> None:
    from pneu_ros.optimize.bundle import design_headlines

    content = {"pressures": [[150e3]], "optimization": {"max_pressure": 0.0, "strength_limit": True,
                                                        "objective": 1e-4, "strength_term": 3e-5}}
    assert design_headlines(content)[-1].startswith("strength: the limit holds the design back (30 % of the objective")
    content["optimization"]["strength_term"] = 1e-8  # a few tets graze their limit
    assert len(design_headlines(content)) == 1
    content["optimization"] |= {"strength_term": 3e-5, "strength_limit": False}
    assert len(design_headlines(content)) == 1
