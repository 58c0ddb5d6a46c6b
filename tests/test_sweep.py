"""Batch runs: one table whatever the engine, resumable, reproducible rows, checked sweep files."""
from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from birthsim import scenario, sim, sweep as sweep_cli
from birthsim.batch import engines, runner, spec as spec_mod, store, worker
from birthsim.batch.spec import SweepError
from birthsim_models import params

REPO = Path(__file__).resolve().parents[1]

# A 1.5 s disturbance-like scenario: one y-only, one both and one x-only plateau.
SHORT = ["duration=1.5", "settle=0.1", "force.y_on=0.2", "force.x_on=0.6", "force.y_off=1.0",
         "force.x_off=1.4", "force.ramp=0.05", "force.measure=0.2"]


def sweep_text(samples=3, extra="", controllers='["backstepping", "impedance"]', name="small"):
    return f"""
[sweep]
name = "{name}"
scenario = "disturbance"
set = {json.dumps(SHORT)}
controllers = {controllers}
samples = {samples}
seed = 7

[plant]
M = {{ dist = "uniform", low = 1.8, high = 2.2 }}
F_c1 = {{ dist = "normal", mean = 15.0, std = 2.0, low = 10.0, high = 20.0 }}
h = {{ dist = "lognormal", median = 30.0, sigma = 0.3 }}

[grid.K_cl]
set = ["schedule.K_cl"]
values = [1500.0, 2250.0]
{extra}"""


@pytest.fixture(scope="module")
def sweep_file(tmp_path_factory):
    p = tmp_path_factory.mktemp("spec") / "small.toml"
    p.write_text(sweep_text())
    return p


@pytest.fixture(scope="module")
def serial(sweep_file, tmp_path_factory):
    """The reference: the small sweep (3 plants x 2 K_cl x 2 controllers) run serially, with figures."""
    out = tmp_path_factory.mktemp("serial")
    rep = runner.run_sweep(sweep_file, out, engine="serial")
    return rep


def _ids(path: Path) -> list[str]:
    return [json.loads(line)["id"] for line in path.read_text().splitlines() if line.strip()]


def _csv(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_small_sweep_table(serial, sweep_file):
    assert serial.complete and serial.total == 12 and serial.status == {"ok": 12}
    rows = _csv(serial.csv)
    assert len(rows) == 12
    head = list(rows[0])
    for col in ("run", "id", "seed", "controller", "M", "F_c1", "h", "K_cl", "status",
                "max_abs_err_single_axis", "max_abs_err_xy",
                "p00_y_err_y_pct", "p01_xy_err_x_pct", "p01_xy_err_y_pct", "p02_x_err_x_pct",
                "p00_y_y_overshoot_pct", "p01_xy_x_settling_s", "p02_x_y_ss_err_mm", "max_plateau_settling_s"):
        assert col in head, col
    assert "p00_y_err_x_pct" not in head                 # the unloaded axis of a y-only plateau
    assert "tracking_rms_x_mm" not in head               # a disturbance scenario has no tracking error
    for r in rows:
        single = max(abs(float(r["p00_y_err_y_pct"])), abs(float(r["p02_x_err_x_pct"])))
        assert float(r["max_abs_err_single_axis"]) == pytest.approx(single, rel=0, abs=0)
        assert 1.8 <= float(r["M"]) <= 2.2 and 10.0 <= float(r["F_c1"]) <= 20.0
    # the same plants for both controllers and every K_cl (common random numbers)
    assert len({(r["M"], r["F_c1"], r["h"]) for r in rows}) == 3
    assert {r["K_cl"] for r in rows} == {"1500.0", "2250.0"}
    for f in ("stiffness_errors.png", "summary_hist.png", "sensitivity.png", "summary.txt", "sweep.toml"):
        assert (serial.out / f).stat().st_size > 0, f


def test_same_table_serial_parallel_and_dask(serial, sweep_file, tmp_path):
    from distributed import LocalCluster
    par = runner.run_sweep(sweep_file, tmp_path / "process", engine="process", jobs=2, figures=False)
    assert par.csv.read_bytes() == serial.csv.read_bytes()
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        dk = runner.run_sweep(sweep_file, tmp_path / "dask", engine="dask", scheduler=cluster.scheduler_address,
                              figures=False)
    assert dk.csv.read_bytes() == serial.csv.read_bytes()
    rows = store.read(dk.out / store.RESULTS)
    assert {r["pid"] for r in rows.values()} == {os.getpid()}        # in-process workers (threads)


def test_cli_dask_local_cluster(serial, sweep_file, tmp_path):
    """--engine dask without --scheduler: a LocalCluster of worker processes."""
    out = tmp_path / "cli_dask"
    rc = sweep_cli.main([str(sweep_file), "--out", str(out), "--engine", "dask", "--jobs", "2",
                         "--no-figures", "--quiet"])
    assert rc == 0
    assert (out / store.TABLE).read_bytes() == serial.csv.read_bytes()
    pids = {r["pid"] for r in store.read(out / store.RESULTS).values()}
    assert os.getpid() not in pids


def test_resume_after_limit(serial, sweep_file, tmp_path):
    out = tmp_path / "limited"
    a = runner.run_sweep(sweep_file, out, engine="serial", limit=5, figures=False)
    assert (a.ran, a.done, a.complete) == (5, 5, False)
    assert len(_csv(a.csv)) == 5
    b = runner.run_sweep(sweep_file, out, engine="process", jobs=2, figures=False)
    assert (b.before, b.ran, b.done, b.complete) == (5, 7, 12, True)
    ids = _ids(out / store.RESULTS)
    assert len(ids) == len(set(ids)) == 12
    assert set(ids) == {t["id"] for t in spec_mod.expand(spec_mod.load(sweep_file))}
    assert b.csv.read_bytes() == serial.csv.read_bytes()
    c = runner.run_sweep(sweep_file, out, engine="serial", figures=False)          # nothing left to do
    assert c.ran == 0 and len(_ids(out / store.RESULTS)) == 12


def _spawn(args):
    return subprocess.Popen([sys.executable, "-m", "birthsim.sweep", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, start_new_session=True, cwd=REPO)


def _wait_lines(path: Path, n: int, proc, timeout=60.0) -> None:
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < timeout:
        if path.exists() and path.read_bytes().count(b"\n") >= n:
            return
        if proc.poll() is not None:
            pytest.fail(f"the sweep ended early: {proc.stderr.read().decode()}")
        time.sleep(0.005)
    pytest.fail(f"{path}: fewer than {n} lines after {timeout} s")


def test_resume_after_kill(serial, tmp_path):
    """SIGKILL mid-sweep, then a torn last line: the restart runs each missing run once."""
    f = tmp_path / "kill.toml"
    f.write_text(sweep_text(samples=8, name="kill"))
    out = tmp_path / "killed"
    proc = _spawn([str(f), "--out", str(out), "--engine", "serial", "--no-figures", "--quiet"])
    res = out / store.RESULTS
    try:
        _wait_lines(res, 3, proc)
        os.killpg(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
        proc.stderr.close()
    before = _ids(res)
    assert 3 <= len(before) < 32
    with open(res, "a") as fh:                       # a crash in the middle of a write
        fh.write('{"id": "cut sh')
    rep = runner.run_sweep(f, out, engine="process", jobs=2, figures=False)
    ids = _ids(res)
    assert rep.complete and rep.before == len(before) and rep.ran == 32 - len(before)
    assert len(ids) == len(set(ids)) == 32 and ids[:len(before)] == before
    assert set(ids) == {t["id"] for t in spec_mod.expand(spec_mod.load(f))}


def test_sigint_finishes_runs_in_flight(tmp_path):
    """Ctrl-C: no new run starts, the runs executing are recorded, the table is written, exit 130."""
    f = tmp_path / "int.toml"
    f.write_text(sweep_text(samples=10, name="int"))
    out = tmp_path / "interrupted"
    proc = _spawn([str(f), "--out", str(out), "--jobs", "2", "--no-figures", "--quiet"])
    try:
        _wait_lines(out / store.RESULTS, 2, proc)
        os.killpg(proc.pid, signal.SIGINT)               # as a terminal does: the whole group
        rc = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        proc.stderr.close()
    ids = _ids(out / store.RESULTS)
    assert rc == 130 and 2 <= len(ids) < 40
    assert len(_csv(out / store.TABLE)) == len(ids)       # every recorded run is in the table
    rep = runner.run_sweep(f, out, engine="serial", figures=False)
    ids = _ids(out / store.RESULTS)
    assert rep.complete and len(ids) == len(set(ids)) == 40


def test_rerun_reproduces_a_row(serial, capsys):
    rows = store.read(serial.out / store.RESULTS)
    rid = sorted(rows)[3]
    row = runner.find_row(serial.out, rid[:8])
    new, diffs = runner.rerun(row)
    assert diffs == [] and new["summary"] == row["summary"] and new["errors"] == row["errors"]
    assert sweep_cli.main([str(serial.out / "sweep.toml"), "--out", str(serial.out), "--rerun", rid]) == 0
    assert "reproduced" in capsys.readouterr().out


def test_plant_variation_reaches_the_plant_only():
    """A run's plant values go into p_plant; the controller keeps its nominal model (p_ctl)."""
    lib = worker._state(True)["lib"]
    sp = spec_mod.parse({"sweep": {"name": "m", "scenario": "disturbance", "set": SHORT,
                                   "controllers": ["backstepping"]},
                         "plant": {"M": [2.0, 2.6]}})
    nominal, heavy = spec_mod.expand(sp)
    assert heavy["plant"] == {"M": 2.6}
    row = worker.run_task(heavy)
    sc = scenario.load("disturbance", SHORT)
    ref = sim.simulate(lib, sc, "backstepping", progress=False, p_plant=params.pack({"M": 2.6}),
                       p_ctl=params.defaults())
    mism = sim.simulate(lib, sc, "backstepping", progress=False, p_plant=params.pack({"M": 2.6}),
                        p_ctl=params.pack({"M": 2.6}))
    from birthsim import metrics
    errs = worker.flatten(metrics.stiffness(ref), metrics.tracking(lib, ref))[0]
    assert row["errors"] == errs
    assert row["errors"] != worker.flatten(metrics.stiffness(mism), metrics.tracking(lib, mism))[0]
    assert row["errors"] != worker.run_task(nominal)["errors"]


def test_ids_and_draws_are_stable(sweep_file, tmp_path):
    sp = spec_mod.load(sweep_file)
    tasks = spec_mod.expand(sp)
    assert [t["id"] for t in tasks] == [t["id"] for t in spec_mod.expand(spec_mod.load(sweep_file))]
    for t in tasks:                                  # a row's plant values follow from its seed
        assert t["plant"] == sp.draw(t["seed"])
    more = tmp_path / "more.toml"
    more.write_text(sweep_text(samples=4))
    ids4 = {t["id"] for t in spec_mod.expand(spec_mod.load(more))}
    assert {t["id"] for t in tasks} < ids4 and len(ids4) == 16       # a larger sweep extends the record
    other = {t["id"] for t in spec_mod.expand(spec_mod.load(sweep_file, ["force.F_x=-40"]))}
    assert not other & {t["id"] for t in tasks}                        # another scenario, other runs


BAD = [
    ("[sweeps]\nname = 'x'\n", "unknown table [sweeps]"),
    ("[sweep]\nname='x'\nscenario='disturbance'\nsampels=3\n", "unknown key 'sampels' in [sweep]; known: controllers,"),
    ("[sweep]\nscenario='disturbance'\n", "missing key 'name'"),
    ("[sweep]\nname='x'\nscenario='nowhere'\n", "'nowhere' not found"),
    ("[sweep]\nname='x'\nscenario='disturbance'\ncontrollers=['pid']\n",
     "sweep.controllers[0] = 'pid' is not one of: backstepping, impedance"),
    ("[sweep]\nname='x'\nscenario='disturbance'\n[plant]\nMass=2.0\n", "unknown key 'Mass' in [plant]; known: M, g,"),
    ("[sweep]\nname='x'\nscenario='disturbance'\n[plant]\nctl_k=[1.2, 1.3]\n",
     "'ctl_k' is read by the controller only"),
    ("[sweep]\nname='x'\nscenario='disturbance'\nsamples=2\nseed=1\n[plant]\nM={dist='gaussian', mean=2.0, std=0.1}\n",
     "plant.M.dist = 'gaussian'"),
    ("[sweep]\nname='x'\nscenario='disturbance'\nsamples=2\nseed=1\n[plant]\nM={dist='normal', mean=2.0}\n",
     "missing key 'std'"),
    ("[sweep]\nname='x'\nscenario='disturbance'\nsamples=2\nseed=1\n[plant]\n"
     "M={dist='uniform', low=1.0, high=3.0, mean=2.0}\n",
     "unknown key 'mean'"),
    ("[sweep]\nname='x'\nscenario='disturbance'\nsamples=2\nseed=1\n[plant]\nM={dist='uniform', low=2.5, high=1.5}\n",
     "plant.M.low = 2.5 kg must be below plant.M.high = 1.5 kg"),
    ("[sweep]\nname='x'\nscenario='disturbance'\nsamples=2\nseed=1\n[plant]\nM={dist='uniform', low=1.0, high=80.0}\n",
     "plant.M.high = 80 kg is outside [0.05, 50] kg"),
    ("[sweep]\nname='x'\nscenario='disturbance'\nsamples=2\nseed=1\n[plant]\n"
     "h={dist='lognormal', median=30.0, sigma=0.5, low=40.0}\n",
     "plant.h.median"),
    ("[sweep]\nname='x'\nscenario='disturbance'\n[plant]\nM=[1.5, 90.0]\n",
     "plant.M[1] = 90 kg is outside [0.05, 50] kg"),
    ("[sweep]\nname='x'\nscenario='disturbance'\n[plant]\nM={linspace=[1.5, 2.5]}\n",
     "plant.M.linspace = [1.5, 2.5] has 2 entries; expected 3"),
    ("[sweep]\nname='x'\nscenario='disturbance'\n[plant]\nM={dist='uniform', low=1.5, high=2.5}\n",
     "missing key 'samples'"),
    ("[sweep]\nname='x'\nscenario='disturbance'\nsamples=3\n", "sweep.samples = 3"),
    ("[sweep]\nname='x'\nscenario='disturbance'\n[grid.K]\nset=['schedule.K_cll']\nvalues=[1.0]\n",
     "grid.K.set: unknown key 'K_cll' in [schedule] (type = 'periods'); "
     "known: B_cl1, B_cl2, K_cl, K_clxy, period, type"),
    ("[sweep]\nname='x'\nscenario='disturbance'\n[grid.K]\nset=['schedule.K_cl']\nvaluez=[1.0]\n",
     "unknown key 'valuez' in [grid.K]; known: labels, linspace, set, values"),
    ("[sweep]\nname='x'\nscenario='disturbance'\n[grid.C]\nset=['ctl_params.C33']\nvalues=[1.0]\n",
     "grid.C.set: unknown key 'C33' in [ctl_params]; known: M,"),
    ("[sweep]\nname='x'\nscenario='disturbance'\n[grid.B]\nset=['schedule.B_cl1', 'schedule.B_cl2']\n"
     "values=[[1.0, 2.0, 3.0]]\n", "grid.B.values"),
    ("[sweep]\nname='x'\nscenario='disturbance'\n[grid.F]\nset=['force.F_x']\nvalues=[-50.0, 'strong']\n",
     "grid point (F = 'strong'): force.F_x = 'strong' is not a number (N)"),
    # bounds of the sweep's own tables, and of the scenario behind it
    ("[sweep]\nname='x'\nscenario='disturbance'\nsamples=0\nseed=1\n[plant]\nM={dist='uniform', low=1.5, high=2.5}\n",
     "sweep.samples = 0 is outside [1, 1000000]"),
    ("[sweep]\nname='x'\nscenario='disturbance'\nsamples=2\nseed=-1\n[plant]\nM={dist='uniform', low=1.5, high=2.5}\n",
     "sweep.seed = -1 is outside [0, 9223372036854775807]"),
    ("[sweep]\nname='x'\nscenario='disturbance'\nsamples=2\nseed=1\n[plant]\nM={dist='normal', mean=2.0, std=-0.1}\n",
     "plant.M.std = -0.1 is outside (0, inf)"),
    ("[sweep]\nname='x'\nscenario='disturbance'\nsamples=2.5\n", "sweep.samples = 2.5 is not an integer"),
    ("[sweep]\nname='x'\nscenario='disturbance'\ncontrollers='both'\n",
     "sweep.controllers = 'both' is not a list of strings"),
    ("[sweep]\nname='x'\nscenario='disturbance'\ncontrollers=['impedance', 'impedance']\n",
     "sweep.controllers = ['impedance', 'impedance']: expected distinct controllers"),
    ("[sweep]\nname='x'\nscenario='disturbance'\nset=['force.F_x=-2000']\n",
     "bad.toml: sweep.set: force.F_x = -2000 N is outside [-500, 500] N"),
    ("[sweep]\nname='x'\nscenario='disturbance'\nset=['durtion=3']\n",
     "bad.toml: sweep.set: unknown key 'durtion' in [scenario]; known: description, dt_control,"),
    ("[sweep]\nname='x'\nscenario='disturbance'\n[plant]\nM={values=[2.0], linspace=[1.0, 2.0, 3]}\n",
     "plant.M.values, plant.M.linspace"),
    ("[sweep]\nname='x'\nscenario='disturbance'\n[grid.K]\nset=['schedule.K_cl']\nlinspace=[1000.0, 2000.0, 2.5]\n",
     "grid.K.linspace = [1000.0, 2000.0, 2.5]: expected [start, stop, number], number a whole number in [1, 10000]"),
    ("[sweep]\nname='x'\nscenario='disturbance'\n[grid.F]\nset=['force.F_x']\nvalues=[-50.0, -2000.0]\n",
     "grid point (F = -2000.0): force.F_x = -2000 N is outside [-500, 500] N"),
    ("[sweep]\nname='x'\nscenario='disturbance'\n[grid.R]\nset=['reference.radius']\nvalues=[0.01]\n",
     "grid.R.set: unknown key 'radius' in [reference] (type = 'constant'); known: x, y, type"),
]


@pytest.mark.parametrize("text, expected", BAD, ids=[e for _, e in BAD])
def test_malformed_sweep_file_names_the_key(tmp_path, text, expected):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(SweepError) as exc:
        spec_mod.expand(spec_mod.load(f))
    assert expected in str(exc.value)


def test_infeasible_grid_point_is_a_row_and_the_sweep_goes_on(tmp_path, capsys):
    """K_cl = 60000 N/m breaks eq. (64) (and the full controller's bandwidth margin) for every controller:
    those rows are 'infeasible' with every violated bound, not simulated; the other grid point runs."""
    f = tmp_path / "infeasible.toml"
    f.write_text(f"""[sweep]
name = "infeasible"
scenario = "disturbance"
set = {json.dumps(SHORT)}
[grid.K_cl]
set = ["schedule.K_cl"]
values = [1500.0, 60000.0]
""")
    out = tmp_path / "out"
    assert sweep_cli.main([str(f), "--out", str(out), "--engine", "serial", "--no-figures"]) == 0
    text = capsys.readouterr().out
    rows = _csv(out / store.TABLE)
    assert [r["status"] for r in rows] == ["ok"] * 3 + ["infeasible"] * 3
    for r in rows[3:]:
        assert "K_cl = 60000.0" in r["message"] and r["max_abs_err_single_axis"] == "", r
    assert "eq. (64)" in rows[3]["message"] and "bandwidth" not in rows[3]["message"]
    assert "force loop faster than the mechanics" in rows[5]["message"]
    line = next(ln for ln in text.splitlines() if ln.startswith("backstepping "))
    assert line.split()[1:6] == ["1", "0", "0", "0", "1"], line       # ok, stop (ok at an end stop), div, err, inf


def test_grid_point_infeasible_for_one_controller_only(tmp_path):
    """K_clxy != 0: the paper's controllers refuse it (eq. 67 renders a diagonal K_cart), the full-model
    controller runs it."""
    f = tmp_path / "kxy.toml"
    f.write_text(f"""[sweep]
name = "kxy"
scenario = "disturbance"
set = {json.dumps(SHORT)}
controllers = ["backstepping", "backstepping_full"]
[grid.K_xy]
set = ["schedule.K_clxy"]
values = [[0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [300.0, 300.0, 300.0, 300.0, 300.0, 300.0]]
labels = ["0", "300"]
""")
    rep = runner.run_sweep(f, tmp_path / "out", engine="serial", figures=False)
    assert rep.complete and rep.status == {"ok": 3, "infeasible": 1}
    rows = {(r["controller"], r["K_xy"]): r for r in _csv(rep.csv)}
    assert rows[("backstepping", "300")]["status"] == "infeasible"
    assert "bound: K_clxy = 0" in rows[("backstepping", "300")]["message"]
    assert rows[("backstepping_full", "300")]["status"] == "ok"


def test_malformed_grid_point_still_refuses_the_sweep(tmp_path, capsys):
    """A grid point whose reference file is missing is malformed, not infeasible: exit 2, nothing runs."""
    (tmp_path / "mine.toml").write_text('[scenario]\nname = "mine"\nduration = 1.0\nsettle = 0.2\n'
                                        '[reference]\ntype = "file"\npath = "nowhere.csv"\n')
    f = tmp_path / "missing.toml"
    f.write_text("""[sweep]
name = "missing"
scenario = "mine.toml"
[grid.cutoff]
set = ["reference.cutoff"]
values = [2.0, 5.0]
""")
    out = tmp_path / "never"
    assert sweep_cli.main([str(f), "--out", str(out), "--engine", "serial"]) == 2
    err = capsys.readouterr().err
    assert "nowhere.csv: cannot read it" in err, err
    assert not (out / store.RESULTS).exists()


def test_second_writer_refused(serial):
    with store.Store(serial.out):
        with pytest.raises(store.StoreBusyError):
            with store.Store(serial.out):
                pass


def test_default_jobs_is_the_usable_cores():
    assert engines.default_jobs() == len(os.sched_getaffinity(0))


def test_resume_with_another_library_build_is_refused(sweep_file, tmp_path):
    out = tmp_path / "mixed"
    runner.run_sweep(sweep_file, out, engine="serial", limit=2, figures=False)
    path = out / store.RESULTS
    lines = [json.loads(x) for x in path.read_text().splitlines()]
    lines[0]["library"] = "0123456789abcdef"                 # as if computed by another build
    path.write_text("".join(json.dumps(x) + "\n" for x in lines))
    with pytest.raises(SweepError, match="library build.*0123456789abcdef"):
        runner.run_sweep(sweep_file, out, engine="serial", figures=False)


# --------------------------------------------------------------------------- studies over several scenarios
def _study_text(extra=""):
    return f"""
[sweep]
name = "study"
scenarios = ["disturbance", "tracking"]
set = ["duration=4", "settle=0.5"]       # the disturbance scenario's first y-only plateau is measured at 2.5-3.5 s
controllers = ["impedance"]

[grid.case]
set = ["params.M", "params.F_c1"]
labels = ["nominal", "heavy"]
values = [[2.0, 15.0], [2.5, 15.0]]
{extra}"""


def test_a_study_over_two_scenarios_reads_each_axis(tmp_path):
    f = tmp_path / "study.toml"
    f.write_text(_study_text())
    sp = spec_mod.load(f)
    tasks = spec_mod.expand(sp)
    assert len(tasks) == 4 and sp.n_runs == 4 and sp.columns[:2] == ["scenario", "case"]
    assert {(t["levels"]["scenario"], t["levels"]["case"]) for t in tasks} == {
        (s, c) for s in ("disturbance", "tracking") for c in ("nominal", "heavy")}
    heavy = [t for t in tasks if t["levels"]["case"] == "heavy"]
    assert all(t["scenario"]["params"]["M"] == 2.5 for t in heavy)        # the plant's, not the controller's
    assert all("M" not in t["scenario"].get("ctl_params", {}) for t in heavy)
    rep = runner.run_sweep(f, tmp_path / "out", engine="serial", figures=True)
    assert rep.status == {"ok": 4}
    recs = _csv(tmp_path / "out" / "by_level.csv")
    by = {(r["axis"], r["level"]): r for r in recs}
    assert set(by) == {("scenario", "disturbance"), ("scenario", "tracking"), ("case", "nominal"), ("case", "heavy")}
    # the disturbance runs measure stiffness, the tracking runs tracking errors
    assert by[("scenario", "disturbance")]["max_abs_err_single_axis"] and not by[("scenario", "disturbance")][
        "tracking_rms_x_mm"]
    assert by[("scenario", "tracking")]["tracking_rms_x_mm"] and not by[("scenario", "tracking")][
        "max_abs_err_single_axis"]
    rows = {r["id"]: r for r in (json.loads(x) for x in (tmp_path / "out" / store.RESULTS).read_text().split("\n")
                                   if x.strip())}
    dist = [r for r in rows.values() if r["levels"]["scenario"] == "disturbance"]
    for lv in ("nominal", "heavy"):           # a level's bias is the mean over its runs of their signed means
        v = [r["summary"]["mean_err_single_axis"] for r in dist if r["levels"]["case"] == lv]
        assert float(by[("case", lv)]["mean_err_single_axis"]) == pytest.approx(sum(v) / len(v), rel=1e-12)
    assert (tmp_path / "out" / "by_level.png").stat().st_size > 0
    assert "against case" in rep.summary and "heavy" in rep.summary


@pytest.mark.parametrize("edit, needle", [
    (lambda t: t.replace('scenarios = ["disturbance", "tracking"]',
                         'scenario = "disturbance"\nscenarios = ["tracking"]'), "give one of sweep.scenario"),
    (lambda t: t.replace('"tracking"]', '"disturbance"]'), "expected distinct scenarios"),
    (lambda t: t.replace('labels = ["nominal", "heavy"]', 'labels = ["nominal"]'), "1 labels for 2 levels"),
    (lambda t: t.replace("[grid.case]", "[grid.scenario]"), "reserved"),
])
def test_bad_studies_are_refused_by_name(tmp_path, edit, needle):
    f = tmp_path / "bad.toml"
    f.write_text(edit(_study_text()))
    with pytest.raises(SweepError, match=needle):
        spec_mod.load(f)
