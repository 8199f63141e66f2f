"""The Python package drives the same engine as the command line: same states, same errors."""

import csv
import math
import os
import subprocess
import tempfile

import numpy as np
import pytest

import optistep


def cli():
    """The command-line binary built by `cargo test --release` (CI sets OPTISTEP_BIN)."""
    path = os.environ.get("OPTISTEP_BIN") or os.path.join(
        os.path.dirname(__file__), "..", "..", "target", "release", "optistep"
    )
    if not os.path.exists(path):
        pytest.skip("no optistep binary (run `cargo build --release` first)")
    return path


def test_a_builtin_scene_steps_to_the_cli_states_exactly():
    steps = 12
    scene = optistep.Scene.load("cloth", resolution=8, steps=steps)
    sim = scene.simulation()
    sim.run(steps)
    with tempfile.TemporaryDirectory() as d:
        out = os.path.join(d, "states.csv")
        subprocess.run(
            [cli(), "run", "cloth", "--resolution", "8", "--steps", str(steps), "--states", out],
            check=True,
            capture_output=True,
        )
        with open(out) as f:
            rows = [r for r in csv.DictReader(f) if int(r["step"]) == steps]
    x = np.array([[float(r[c]) for c in "xyz"] for r in rows])
    v = np.array([[float(r["v" + c]) for c in "xyz"] for r in rows])
    # The CSV prints each f64 so that it reads back exactly: equal, not close.
    assert np.array_equal(sim.positions, x)
    assert np.array_equal(sim.velocities, v)
    assert sim.time == pytest.approx(steps * scene.dt, rel=1e-15)


def test_step_statistics_have_every_field():
    sim = optistep.Scene.load("cloth-ground", resolution=6).simulation()
    stats = sim.step()
    assert stats["step"] == 1 and stats["status"] == "converged"
    assert stats["newton_iterations"] >= 1
    stages = sum(stats[k] for k in ("assembly_ms", "factorization_ms", "solve_ms", "line_search_ms"))
    assert stages <= stats["total_ms"] * (1 + 1e-9)
    assert sim.positions.shape == (36, 3) and sim.velocities.shape == (36, 3)


def test_bad_input_raises_value_error_naming_the_keyword():
    with pytest.raises(ValueError, match=r"^dt: must be finite and > 0 s, got -1$"):
        optistep.Scene.load("cloth", dt=-1.0)
    with pytest.raises(ValueError, match=r"^line_search: unknown line search"):
        optistep.Scene.load("cloth", line_search="sideways")
    with pytest.raises(ValueError, match=r"^max_iterations: must be an integer"):
        optistep.Scene.load("cloth", max_iterations=2.5)
    with pytest.raises(ValueError, match=r"^trust_region_after: must be >= 0, got -1"):
        optistep.Scene.load("cloth", trust_region_after=-1)
    with pytest.raises(ValueError, match=r"^trust_region_after: hands `adaptive` over"):
        optistep.Scene.load("cloth", hessian="projected", trust_region_after=3)
    with pytest.raises(ValueError, match=r"^nonmonotone: the weight of the non-monotone average must be in \[0, 1\], got 2$"):
        optistep.Scene.load("cloth", nonmonotone=2.0)
    with pytest.raises(ValueError, match=r'^nonmonotone: acts in the robust-armijo tail .* it does nothing with hessian = "projected"$'):
        optistep.Scene.load("cloth", hessian="projected", nonmonotone=0.85)
    with pytest.raises(ValueError, match=r"^preconditioner: unknown preconditioner `ilu`"):
        optistep.Scene.load("cloth", preconditioner="ilu")
    with pytest.raises(ValueError, match=r"^preconditioner_precision: unknown precision `half`"):
        optistep.Scene.load("cloth", preconditioner_precision="half")
    with pytest.raises(ValueError, match=r"^tension: unknown tension `dual`"):
        optistep.Scene.load("cloth", tension="dual")
    with pytest.raises(ValueError, match=r"^modification: unknown modification `diagonal`"):
        optistep.Scene.load("cloth", modification="diagonal")
    assert optistep.Scene.load("cloth").modification == "modified-cholesky"
    assert optistep.Scene.load("cloth", modification="shift").modification == "shift"
    assert optistep.Scene.load("cloth", modification="project").modification == "project"
    with pytest.raises(ValueError, match=r'^modification: "project" takes the projected Hessian .* hessian = "exact" cannot'):
        optistep.Scene.load("cloth", hessian="exact", modification="project")
    with pytest.raises(ValueError, match=r"^fallback: unknown fallback strategy `dense`"):
        optistep.Scene.load("cloth", fallback="dense")
    assert optistep.Scene.load("cloth").fallback == "progressive"
    assert optistep.Scene.load("cloth", fallback="none").fallback == "none"
    with pytest.raises(ValueError, match=r"^on_unconverged: unknown policy `ignore`"):
        optistep.Scene.load("cloth", on_unconverged="ignore")
    assert optistep.Scene.load("cloth").on_unconverged == "error"
    assert optistep.Scene.load("cloth", on_unconverged="fallback-then-accept").on_unconverged \
        == "fallback-then-accept"
    with pytest.raises(ValueError, match=r"^saddles: unknown policy `ignore`"):
        optistep.Scene.load("cloth", saddles="ignore")
    assert optistep.Scene.load("cloth").saddles == "escape"
    assert optistep.Scene.load("cloth", saddles="accept").saddles == "accept"
    with pytest.raises(ValueError, match=r"^dtt: unknown keyword argument"):
        optistep.Scene.load("cloth", dtt=0.01)
    with pytest.raises(ValueError, match=r"neither a file nor a built-in scene"):
        optistep.Scene.load("no-such-scene")
    with pytest.raises(ValueError, match=r"integrator"):
        optistep.Scene.from_toml("name = 'x'\n[integrator]\nmethod = 'sideways'\n")


def test_an_exception_in_a_callback_reaches_the_caller_with_the_state_intact():
    sim = optistep.Scene.load("cloth", resolution=6).simulation()

    class Stop(Exception):
        pass

    seen = []

    def callback(stats):
        seen.append(stats["step"])
        # The simulation can be read from inside the callback.
        assert sim.positions.shape == (36, 3)
        if stats["step"] == 3:
            raise Stop("enough")

    with pytest.raises(Stop, match="enough"):
        sim.run(10, callback=callback)
    assert seen == [1, 2, 3] and sim.steps_taken == 3
    sim.step()
    assert sim.steps_taken == 4


def test_run_calls_back_every_n_steps():
    sim = optistep.Scene.load("chain").simulation()
    seen = []
    sim.run(9, every=3, callback=lambda s: seen.append(s["step"]))
    assert seen == [3, 6, 9]
    with pytest.raises(ValueError, match=r"^every: must be > 0"):
        sim.run(1, every=0)


def test_scenes_lists_the_builtins():
    names = [n for n, _ in optistep.scenes()]
    assert "cloth" in names and "drape" in names


def solver_of(scene):
    """The solver keywords that reproduce `scene`'s settings."""
    return dict(
        dt=scene.dt,
        method=scene.method,
        tolerance=scene.tolerance,
        max_iterations=scene.max_iterations,
        line_search=scene.line_search,
        hessian=scene.hessian,
    )


def same_run(a, b, steps):
    sa, sb = a.simulation(), b.simulation()
    sa.run(steps)
    sb.run(steps)
    assert np.array_equal(sa.positions, sb.positions)
    assert np.array_equal(sa.velocities, sb.velocities)
    return sa


def test_a_spring_system_from_arrays_is_the_scene_it_came_from():
    scene = optistep.Scene.load("cloth", resolution=7)
    ends, k, rest = scene.springs
    # Lists work as well as arrays.
    same = optistep.Scene.from_arrays(
        scene.positions.tolist(),
        scene.masses,
        fixed=scene.fixed,
        springs=ends,
        stiffness=k,
        rest_length=rest,
        gravity=scene.gravity,
        **solver_of(scene),
    )
    sim = same_run(scene, same, 15)
    assert sim.steps_taken == 15


def test_a_membrane_with_dihedral_bending_from_arrays_is_the_cloth_scene():
    # stiff-cloth's [cloth] material, given as keywords on its own mesh.
    scene = optistep.Scene.load("stiff-cloth", resolution=6)
    same = optistep.Scene.from_arrays(
        scene.positions,
        scene.masses,
        fixed=scene.fixed,
        triangles=scene.triangles,
        youngs_modulus=1e7,
        poisson_ratio=0.3,
        thickness=1e-3,
        bending_model="dihedral",
        bending_stiffness=1e-4,
        gravity=scene.gravity,
        **solver_of(scene),
    )
    same_run(scene, same, 10)
    # A different modulus is a different run: the comparison can fail.
    other = optistep.Scene.from_arrays(
        scene.positions, scene.masses, fixed=scene.fixed, triangles=scene.triangles,
        youngs_modulus=2e7, bending_model="dihedral", bending_stiffness=1e-4,
        gravity=scene.gravity, **solver_of(scene),
    )
    with pytest.raises(AssertionError):
        same_run(scene, other, 10)


def test_bad_arrays_are_named():
    x = np.zeros((3, 3))
    x[1, 0] = x[2, 1] = 1.0
    m = np.ones(3)
    with pytest.raises(ValueError, match=r"^positions: must be an \(n, 3\) array"):
        optistep.Scene.from_arrays(np.zeros(6), m)
    with pytest.raises(ValueError, match=r"^springs\[1\]: node 7 does not exist \(there are 3\)"):
        optistep.Scene.from_arrays(x, m, springs=[[0, 1], [1, 7]], stiffness=10.0)
    with pytest.raises(ValueError, match=r"^stiffness\[0\]: must be finite and >= 0"):
        optistep.Scene.from_arrays(x, m, springs=[[0, 1]], stiffness=-1.0)
    with pytest.raises(ValueError, match=r"^masses\[2\]"):
        optistep.Scene.from_arrays(x, [1.0, 1.0, 0.0])
    with pytest.raises(ValueError, match=r"^youngs_modulus: needs triangles"):
        optistep.Scene.from_arrays(x, m, youngs_modulus=1e5)
    with pytest.raises(ValueError, match=r"^bending_model: unknown model"):
        optistep.Scene.from_arrays(x, m, triangles=[[0, 1, 2]], bending_model="cubic", bending_stiffness=1.0)
    with pytest.raises(ValueError, match=r"^positions\[1\]: must be finite"):
        y = x.copy()
        y[1, 2] = np.nan
        optistep.Scene.from_arrays(y, m)


def read_csv(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_a_work_precision_study_matches_the_cli_csv_but_for_seconds():
    import optistep.study

    scene = optistep.Scene.load("smooth-chain")
    kw = dict(methods=["backward-euler", "newmark:0.3:0.6"], dts=[0.02, 0.01], t_end=0.4)
    rows = optistep.study.work_precision(scene, repeats=1, **kw)
    with tempfile.TemporaryDirectory() as d:
        subprocess.run(
            [cli(), "study", "work-precision", "smooth-chain", "--methods", "backward-euler,newmark:0.3:0.6",
             "--dts", "0.02,0.01", "--t-end", "0.4", "--repeats", "1", "--out", d],
            check=True, capture_output=True,
        )
        expected = read_csv(os.path.join(d, "work_precision.csv"))
    assert len(expected) == 4 and all(len(v) == 4 for v in rows.values())
    assert set(rows) == set(expected[0])
    for k, e in enumerate(expected):
        for column, text in e.items():
            if column == "seconds":
                assert rows[column][k] > 0
            elif column in ("method", "line_search", "status", "host"):
                assert rows[column][k] == text, column
            else:
                assert float(rows[column][k]) == float(text), column


def test_an_order_study_fits_the_theoretical_orders():
    import optistep.study

    scene = optistep.Scene.load("smooth-chain")
    points, slopes = optistep.study.order(
        scene, methods=["backward-euler", "trapezoid"], dts=[0.02, 0.01, 0.005], t_end=0.4
    )
    assert list(points["method"]) == ["backward-euler"] * 3 + ["trapezoid"] * 3
    assert list(slopes["theoretical_order"]) == [1, 2]
    assert slopes["fitted_slope"] == pytest.approx([1.0, 2.0], abs=0.15)
    with pytest.raises(ValueError, match=r"^methods"):
        optistep.study.order(scene, methods=["sideways"])
    with pytest.raises(ValueError, match=r"^dts: "):
        optistep.study.order(scene, dts=[-0.01])


class PySprings:
    """k/2 (|x_a - x_b| - L)^2 for each spring, written in NumPy."""

    def __init__(self, ends, k, rest):
        self.ends, self.k, self.rest = np.asarray(ends), np.asarray(k), np.asarray(rest)

    def _parts(self, x):
        d = x[self.ends[:, 0]] - x[self.ends[:, 1]]
        length = np.linalg.norm(d, axis=1)
        return d, length

    def energy(self, x):
        _, length = self._parts(x)
        return float(0.5 * np.sum(self.k * (length - self.rest) ** 2))

    def gradient(self, x):
        d, length = self._parts(x)
        f = (self.k * (length - self.rest) / length)[:, None] * d
        g = np.zeros_like(x)
        np.add.at(g, self.ends[:, 0], f)
        np.add.at(g, self.ends[:, 1], -f)
        return g

    def hessian(self, x):
        d, length = self._parts(x)
        u = d / length[:, None]
        rows, cols, vals = [], [], []
        for s, (a, b) in enumerate(self.ends):
            t = self.k[s] * (1 - self.rest[s] / length[s])
            block = self.k[s] * np.outer(u[s], u[s]) + t * (np.eye(3) - np.outer(u[s], u[s]))
            for (p, q, sign) in ((a, a, 1), (b, b, 1), (a, b, -1), (b, a, -1)):
                for i in range(3):
                    for j in range(3):
                        rows.append(3 * p + i)
                        cols.append(3 * q + j)
                        vals.append(sign * block[i, j])
        return np.array(rows), np.array(cols), np.array(vals)


def chain_arrays(n=6):
    x = np.array([[0.3 * i, 0.0, 0.0] for i in range(n)])
    ends = np.array([[i, i + 1] for i in range(n - 1)])
    fixed = np.zeros(n, dtype=bool)
    fixed[0] = True
    return x, np.full(n, 0.1), fixed, ends


def test_a_python_spring_energy_reproduces_the_builtin_spring():
    x, m, fixed, ends = chain_arrays()
    k, rest = np.full(len(ends), 50.0), np.full(len(ends), 0.25)
    # The Python term has no mixed form: the built-in springs take the same (primal) path.
    builtin = optistep.Scene.from_arrays(x, m, fixed=fixed, springs=ends, stiffness=k, rest_length=rest,
                                         steps=80, tolerance=1e-8, tension="primal")
    bare = optistep.Scene.from_arrays(x, m, fixed=fixed, steps=80, tolerance=1e-8)
    a = builtin.simulation()
    b = bare.simulation(energies=[PySprings(ends, k, rest)])
    for _ in range(80):
        sa, sb = a.step(), b.step()
        assert sa["newton_iterations"] == sb["newton_iterations"]
        assert np.max(np.abs(a.positions - b.positions)) < 1e-12
    assert abs(a.energy() - b.energy()) < 1e-12


def test_check_derivatives_catches_a_wrong_gradient():
    x, _, _, ends = chain_arrays()
    good = PySprings(ends, np.full(len(ends), 50.0), np.full(len(ends), 0.25))
    y = x + 0.05 * np.random.default_rng(1).standard_normal(x.shape)
    r = optistep.check_derivatives(good, y)
    assert r["ok"] and r["gradient_error"] < 1e-6 and r["hessian_error"] < 1e-6

    class Wrong(PySprings):
        def gradient(self, x):
            return 0.5 * super().gradient(x)  # a dropped factor of two

    r = optistep.check_derivatives(Wrong(ends, good.k, good.rest), y)
    assert not r["ok"] and r["gradient_error"] > 0.1


def test_an_exception_in_an_energy_reaches_the_caller_with_the_state_intact():
    x, m, fixed, ends = chain_arrays()
    springs = PySprings(ends, np.full(len(ends), 50.0), np.full(len(ends), 0.25))

    class Boom(Exception):
        pass

    class Failing(PySprings):
        calls = 0

        def energy(self, x):
            Failing.calls += 1
            if Failing.calls > 20:
                raise Boom("inside energy")
            return super().energy(x)

    sim = optistep.Scene.from_arrays(x, m, fixed=fixed).simulation(
        energies=[Failing(ends, springs.k, springs.rest)]
    )
    with pytest.raises(Boom, match="inside energy"):
        for _ in range(100):
            before, taken = sim.positions.copy(), sim.steps_taken
            sim.step()
    assert sim.steps_taken == taken and np.array_equal(sim.positions, before)


def test_a_hessian_whose_pattern_changes_is_refused():
    x, m, fixed, ends = chain_arrays()

    class Shifting(PySprings):
        calls = 0

        def hessian(self, x):
            Shifting.calls += 1
            r, c, v = super().hessian(x)
            return (r, c, v) if Shifting.calls == 1 else (r[::-1], c[::-1], v[::-1])

    sim = optistep.Scene.from_arrays(x, m, fixed=fixed).simulation(
        energies=[Shifting(ends, np.full(len(ends), 50.0), np.full(len(ends), 0.25))]
    )
    with pytest.raises(ValueError, match=r"pattern must stay the same"):
        sim.run(5)


def test_without_a_hessian_finite_differences_stand_in_with_a_warning():
    x, m, fixed, ends = chain_arrays(4)
    k, rest = np.full(len(ends), 50.0), np.full(len(ends), 0.25)

    class NoHessian:
        def __init__(self):
            self.s = PySprings(ends, k, rest)

        def energy(self, x):
            return self.s.energy(x)

        def gradient(self, x):
            return self.s.gradient(x)

    with pytest.warns(UserWarning, match="finite-difference Hessian"):
        sim = optistep.Scene.from_arrays(x, m, fixed=fixed, tolerance=1e-8).simulation(energies=[NoHessian()])
    ref = optistep.Scene.from_arrays(x, m, fixed=fixed, springs=ends, stiffness=k, rest_length=rest,
                                     tolerance=1e-8).simulation()
    sim.run(20)
    ref.run(20)
    assert np.max(np.abs(sim.positions - ref.positions)) < 1e-6


def test_a_line_search_study_matches_the_cli_csvs_but_for_times():
    import optistep.study

    scene = optistep.Scene.load("cloth", resolution=6)
    per_iter, per_step = optistep.study.line_search(
        scene, line_searches=["robust-armijo", "backtracking"], hessians=["projected", "adaptive", "trust-region"],
        steps=4,
    )
    # The trust region's steps need the Newton estimate, the others' do not: both kinds of row.
    estimates = np.asarray(per_iter["newton_estimate"])
    assert np.isnan(estimates).any() and not np.isnan(estimates).all()
    with tempfile.TemporaryDirectory() as d:
        subprocess.run(
            [cli(), "study", "line-search", "cloth", "--resolution", "6", "--line-searches",
             "robust-armijo,backtracking", "--hessians", "projected,adaptive,trust-region", "--study-steps", "4",
             "--out", d],
            check=True, capture_output=True,
        )
        for got, name, timed in ((per_iter, "line_search.csv", "elapsed_s"),
                                 (per_step, "line_search_steps.csv", "seconds")):
            expected = read_csv(os.path.join(d, name))
            assert set(got) == set(expected[0]), name
            assert all(len(v) == len(expected) for v in got.values()), name
            for k, e in enumerate(expected):
                for column, text in e.items():
                    if column == timed:
                        continue
                    value = got[column][k]
                    if isinstance(value, str):
                        assert value == text, (name, column)
                    elif text == "":
                        # No estimate was needed: NaN in Python, an empty field in the CSV.
                        assert math.isnan(value), (name, column)
                    else:
                        assert float(value) == float(text), (name, column)


def test_ctrl_c_stops_a_run_between_steps_with_the_state_intact():
    import signal
    import threading

    sim = optistep.Scene.load("cloth", resolution=12).simulation()
    seen = []
    timer = threading.Timer(0.3, lambda: signal.raise_signal(signal.SIGINT))
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            sim.run(100000, callback=lambda s: seen.append(s["step"]))
    finally:
        timer.cancel()
    # Stopped between steps: the state is that of the last step taken, whose callback either
    # ran or was the code the interrupt landed in.
    assert 0 < sim.steps_taken < 100000 and sim.steps_taken - seen[-1] in (0, 1)
    assert sim.time == pytest.approx(sim.steps_taken * optistep.Scene.load("cloth").dt, rel=1e-12)


SQUARE_OBJ = "v 0 0 0\nv 1 0 0\nv 1 0 1\nv 0 0 1\nvt 0 0\nvt 1 0\nvt 1 1\nvt 0 1\nf 1/1 2/2 3/3 4/4\n"
MESH_SCENE = """
gravity = [0.0, -9.81, 0.0]
[integrator]
steps = 3
[mesh]
file = "square.obj"
origin = [0.0, 1.0, 0.0]
uv_scale = 0.5
area_density = 0.3
youngs_modulus = 1e4
bending_stiffness = 1e-5
pinned = [0]
"""


def test_a_mesh_scene_reads_its_obj_beside_the_scene_file(tmp_path, monkeypatch):
    (tmp_path / "square.obj").write_text(SQUARE_OBJ)
    (tmp_path / "mesh.toml").write_text(MESH_SCENE)
    monkeypatch.chdir("/")
    scene = optistep.Scene.load(str(tmp_path / "mesh.toml"))
    np.testing.assert_array_equal(
        scene.positions, [[0, 1, 0], [1, 1, 0], [1, 1, 1], [0, 1, 1]])
    np.testing.assert_array_equal(scene.triangles, [[0, 1, 2], [0, 2, 3]])
    # Lumped from the UV layout (0.5 m square), not the 1 m positions.
    assert scene.masses.sum() == pytest.approx(0.3 * 0.25, rel=1e-14)
    np.testing.assert_allclose(
        scene.masses, optistep.lumped_masses(
            [[0, 0, 0], [0.5, 0, 0], [0.5, 0.5, 0], [0, 0.5, 0]],
            scene.triangles, 0.3), rtol=1e-14)
    sim = scene.simulation()
    sim.run(3)
    assert sim.time == pytest.approx(0.03)
    # The stretched square contracts towards its half-size layout.
    assert np.ptp(sim.positions[:, 0]) < 1.0
    # As text, the file is found from the working directory.
    monkeypatch.chdir(tmp_path)
    again = optistep.Scene.from_toml(MESH_SCENE)
    np.testing.assert_array_equal(again.masses, scene.masses)


def test_a_bad_mesh_raises_value_error_naming_file_and_element(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "square.obj").write_text(SQUARE_OBJ.replace("f 1/1 2/2 3/3 4/4", "f 1/1 2/2 7/3"))
    with pytest.raises(ValueError, match=r"^mesh.file: square.obj: face 0 \(line 9\) refers to vertex 7"):
        optistep.Scene.from_toml(MESH_SCENE)
    with pytest.raises(ValueError, match="mesh.file: cannot read"):
        optistep.Scene.from_toml(MESH_SCENE.replace("square.obj", "none.obj"))
    with pytest.raises(ValueError, match="density: must be finite and > 0"):
        optistep.lumped_masses([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]], -1.0)


def test_the_builtin_mesh_scene_loads_from_python():
    scene = optistep.Scene.load("tablecloth")
    assert scene.positions.shape == (469, 3)
    assert scene.triangles.shape == (864, 3)


def test_a_tolerance_study_matches_the_cli_csv_but_for_seconds():
    import optistep.study

    scene = optistep.Scene.load("smooth-chain")
    rows = optistep.study.tolerance(scene, t_end=0.2)
    with tempfile.TemporaryDirectory() as d:
        subprocess.run(
            [cli(), "study", "tolerance", "smooth-chain", "--t-end", "0.2", "--repeats", "1", "--out", d],
            check=True, capture_output=True,
        )
        expected = read_csv(os.path.join(d, "tolerance.csv"))
    assert len(expected) == 9 + 5 and set(rows) == set(expected[0])
    for k, e in enumerate(expected):
        for column, text in e.items():
            if column == "seconds":
                assert rows[column][k] > 0
            elif column in ("method", "status"):
                assert rows[column][k] == text, column
            elif column == "tolerance" and text == "":
                assert np.isnan(rows[column][k])
            else:
                assert float(rows[column][k]) == float(text), column
    # Looser tolerances are further from the converged solution.
    assert rows["error_final"][0] > rows["error_final"][8]
    with pytest.raises(ValueError, match=r"^t_end: must be finite"):
        optistep.study.tolerance(scene, t_end=-1.0)


def test_studies_plot_nothing_unless_asked_and_then_what_the_cli_writes(tmp_path, monkeypatch):
    import optistep.study

    monkeypatch.chdir(tmp_path)
    scene = optistep.Scene.load("smooth-chain")
    kw = dict(methods=["backward-euler", "trapezoid"], dts=[0.02, 0.01], t_end=0.4)
    optistep.study.order(scene, **kw)
    assert list(tmp_path.iterdir()) == []
    out = tmp_path / "order"
    points, slopes = optistep.study.order(scene, out=str(out), **kw)
    for f in ["order.csv", "order_slopes.csv", "order.svg", "order.png"]:
        assert (out / f).is_file(), f
    written = read_csv(out / "order.csv")
    assert [float(r["error_final"]) for r in written] == list(points["error_final"])
    fitted = read_csv(out / "order_slopes.csv")
    assert [float(r["fitted_slope"]) for r in fitted] == pytest.approx(list(slopes["fitted_slope"]), abs=5e-4)
    rows = optistep.study.tolerance(scene, t_end=0.2, out=str(tmp_path / "tol"))
    assert len(read_csv(tmp_path / "tol" / "tolerance.csv")) == len(rows["method"])
    assert (tmp_path / "tol" / "tolerance.png").is_file()


def test_the_hand_over_keywords_take_effect():
    default = optistep.Scene.load("bench-cloth", resolution=24)
    assert default.trust_region_after == 4 and default.preconditioner_precision == "single"
    off = optistep.Scene.load(
        "bench-cloth", resolution=24, trust_region_after=0, preconditioner_precision="double"
    )
    assert off.trust_region_after == 0 and off.preconditioner_precision == "double"
    assert optistep.Scene.load("cloth", hessian="projected").trust_region_after == 0
    assert default.preconditioner == "exact"
    assert optistep.Scene.load("cloth", preconditioner="projected").preconditioner == "projected"
    # Without the hand-over no step runs an inner (CG) iteration; with it, the long steps do.
    sim_off, sim_on = off.simulation(), default.simulation()
    off_inner = [sim_off.step()["inner_iterations"] for _ in range(15)]
    on_inner = [sim_on.step()["inner_iterations"] for _ in range(15)]
    assert sum(off_inner) == 0
    assert sum(on_inner) > 0


def test_the_mixed_tension_default_changes_the_path_not_the_solution():
    primal = optistep.Scene.load("bench-cloth", resolution=16, tension="primal")
    mixed = optistep.Scene.load("bench-cloth", resolution=16)
    assert primal.tension == "primal" and mixed.tension == "mixed"
    a, b = primal.simulation(), mixed.simulation()
    its_a = [a.step()["newton_iterations"] for _ in range(20)]
    its_b = [b.step()["newton_iterations"] for _ in range(20)]
    # Another Newton path: the iteration counts differ ...
    assert its_a != its_b
    # ... to the same steps: each converges to ‖Δx‖∞/h < 1e-5 m/s (a last Newton step below
    # 1.7e-7 m, the error after it quadratically smaller); measured 1e-12 m after 20 steps.
    assert np.abs(a.positions - b.positions).max() < 1e-8


def test_fallback_then_accept_keeps_a_step_neither_strategy_converges():
    # Five iterations converge `stiff-cloth-1000`'s first step under neither `adaptive` nor
    # its fallback `progressive`: `error` stops there, `fallback-then-accept` keeps the
    # fallback's iterate after both attempts, `accept` keeps the first attempt's alone.
    def first(policy):
        sim = optistep.Scene.load(
            "stiff-cloth-1000", max_iterations=5, on_unconverged=policy
        ).simulation()
        return sim.step()

    with pytest.raises(RuntimeError, match=r"^step 1: Newton did not converge in 10 iterations"):
        first("error")
    both = first("fallback-then-accept")
    assert both["status"] == "unconverged"
    assert (both["fallbacks"], both["newton_iterations"]) == (1, 10)
    assert both["message"].endswith("with `progressive`, after `adaptive` did not converge either")
    alone = first("accept")
    assert alone["status"] == "unconverged"
    assert (alone["fallbacks"], alone["newton_iterations"]) == (0, 5)


def test_a_saddle_the_benchmark_cloth_stops_at_is_left_under_the_default():
    # The 32² benchmark cloth's step 8 converges, under `saddles="accept"`, at a compressed
    # state whose Hessian is indefinite (a saddle of the step's potential); under the default
    # `escape` the solver leaves it along negative curvature once, and the cloth follows
    # another path from there. Both under the μ ladder (`modification="shift"`), on whose path
    # the saddle lies: the default modified Cholesky's path meets none in these 10 steps.
    def run(**keys):
        sim = optistep.Scene.load(
            "bench-cloth", resolution=32, modification="shift", **keys
        ).simulation()
        escapes = sum(sim.step()["negative_curvature_steps"] for _ in range(10))
        return escapes, sim.positions

    escaped, x_escape = run()
    kept, x_kept = run(saddles="accept")
    assert (escaped, kept) == (1, 0)
    assert np.abs(x_escape - x_kept).max() > 1e-6
