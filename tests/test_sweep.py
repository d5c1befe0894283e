"""tibrick sweep (issue 13, item 1): points on a local Dask cluster, each an ordinary
run directory; checked up front, resumable, failures recorded; sweep.csv / sweep.json."""
from __future__ import annotations

import importlib.util
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tibrick import rundir, runtime, sweep
from tibrick.analysis import measures
from tibrick.cli import main
from tibrick.errors import InputError

ROOT = Path(__file__).resolve().parents[1]

# a tiny wall: a few hundred steps of ~100 bricks (the cost of a point is mostly compiling)
TINY = """
[scene]
name = "tiny"
[wall]
nx = 8
ny = 8
[[excitation]]
kind = "pulse"
dof = "u1"
amplitude = 1e-4
omega = 1e5
[time]
t_end = 3e-4
[output]
every = 1
snapshots = [1.5e-4, 3e-4]
fields = ["umag"]
[[output.probe]]
name = "A"
at = [0.12, 0.0]
"""


@pytest.fixture()
def tiny(tmp_path):
    p = tmp_path / "tiny.toml"
    p.write_text(TINY)
    return p


def cli(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


# ------------------------------------------------------------------ axes, points, names
def test_values_split_at_top_level_commas_only():
    assert sweep.split_values("1e11,2e11") == ["1e11", "2e11"]
    assert sweep.split_values('["umag", "u1"],["u2"]') == ['["umag", "u1"]', '["u2"]']
    assert sweep.split_values('"a,b",c') == ['"a,b"', "c"]
    assert sweep.split_values("[0.1, 0.2], [0.3, 0.4]") == ["[0.1, 0.2]", "[0.3, 0.4]"]


def test_grid_is_a_product_and_zip_one_axis_in_command_line_order():
    axes = sweep.parse_axes([("grid", "mortar.h=1e11,2e11"), ("zip", "excitation.0.omega=1e4,2e4,3e4"),
                             ("grid", "wall.nx=5,6"), ("zip", "excitation.0.amplitude=1,2,3")])
    assert [(a.kind, a.keys) for a in axes] == [("grid", ("mortar.h",)),
                                                ("zip", ("excitation.0.omega", "excitation.0.amplitude")),
                                                ("grid", ("wall.nx",))]
    combos = sweep._combinations(axes)
    assert len(combos) == 2 * 3 * 2
    assert combos[0] == [("mortar.h", "1e11"), ("excitation.0.omega", "1e4"), ("excitation.0.amplitude", "1"),
                         ("wall.nx", "5")]
    assert combos[3] == [("mortar.h", "1e11"), ("excitation.0.omega", "2e4"), ("excitation.0.amplitude", "2"),
                         ("wall.nx", "6")]
    assert sweep.point_name(3, 12, combos[3]) == "p003_mortar.h=1e11_excitation.0.omega=2e4_excitation.0.amplitude=2_wall.nx=6"
    assert sweep.point_name(7, 2000, [("output.fields", '["umag"]')]) == "p0007_output.fields=umag"
    assert sweep.point_name(1, 2, [("output.probe.0.at", "[-0.5, 0.25]")]) == "p001_output.probe.0.at=-0.5,0.25"
    assert sweep.point_name(1, 2, [("scene.name", '"a/b c"')]) == "p001_scene.name=a-bc"
    for bad in ([("zip", "mortar.h=1,2"), ("zip", "mortar.k=1,2,3")],      # zipped lengths differ
                [("grid", "mortar.h=1,2"), ("grid", "mortar.h=3")],        # a key twice
                [("grid", "output.dir=a,b")],                              # the sweep sets it
                [("grid", "mortar.h")], [("grid", "mortar.h=1,,2")], []):
        with pytest.raises(InputError):
            sweep.parse_axes(bad)


def test_a_bad_override_exits_2_before_anything_runs(tiny, tmp_path, capsys):
    out = tmp_path / "sw"
    rc, so, err = cli(capsys, "sweep", tiny, "--grid", "wall.nx=6,7", "--grid", "mortar.h=2e11,-1",
                      "--out", out, "--workers", "2")
    assert rc == 2 and so == "" and len(err.strip().splitlines()) == 1, err
    assert "p001_wall.nx=6_mortar.h=-1" in err and "mortar.h = -1" in err and "positive" in err
    assert str(tiny) in err and "Traceback" not in err
    assert not out.exists()                                     # nothing written, nothing run
    for argv in (["--grid", "wall.nx=6", "--workers", "2", "--scheduler", "tcp://127.0.0.1:8786"],
                 ["--grid", "wall.nx=6", "--scheduler", "localhost"],
                 ["--grid", "wall.nx=6", "--workers", "0"],
                 ["--zip", "wall.nx=6,7", "--zip", "wall.ny=6"],
                 ["--grid", "wall.pattern=running_bond,hexagonal"],
                 ["--grid", "no_such.key=1"],
                 ["--grid", "wall.nx=6", "--threads", "0"],
                 *([["--grid", "wall.nx=6", "--dashboard"]] if importlib.util.find_spec("bokeh") is None else []),
                 *([["--grid", "wall.nx=6", "--arch", "cuda"]] if not runtime._cuda_available() else [])):
        rc, so, err = cli(capsys, "sweep", tiny, *argv, "--out", out)
        assert rc == 2 and len(err.strip().splitlines()) == 1 and not out.exists(), (argv, err)


# ------------------------------------------------------------------ measured quantities
def test_dominant_frequency_and_the_largest_dof():
    t = np.arange(400) * 2e-6
    f = 3170.0
    a = np.column_stack([1e-4 * np.sin(2 * np.pi * f * t) * np.exp(-t / 3e-4),
                         3e-4 * np.sin(2 * np.pi * 1.7 * f * t),
                         1e-3 * np.sin(2 * np.pi * 0.6 * f * t)])
    m = measures.probe_measures(t, {"A": a}, body_size=0.03)
    assert m["A.f_u1_hz"] == pytest.approx(f, rel=0.02)                 # decaying: close
    assert m["A.f_u2_hz"] == pytest.approx(1.7 * f, rel=1e-6)           # one sinusoid: exact,
    assert m["A.f_theta3_hz"] == pytest.approx(0.6 * f, rel=1e-6)       # even over 1.5 periods
    assert m["A.f_dof"] == "u2" and m["A.f_hz"] == m["A.f_u2_hz"]      # 0.03 x 1e-3 rad < 3e-4 m
    m = measures.probe_measures(t, {"A": a}, body_size=1.0)
    assert m["A.f_dof"] == "theta3"                                    # 1 m x 1e-3 rad > 3e-4 m
    assert m["A.peak_u2"] == pytest.approx(3e-4, rel=1e-3)
    still = measures.probe_measures(t, {"B": np.zeros((400, 3))}, 0.03)
    assert still["B.f_hz"] is None and still["B.f_dof"] is None and still["B.peak_u1"] == 0.0
    assert list(still) == measures.probe_columns(["B"])


# ------------------------------------------------------------------ on Dask
def _listening(proc) -> list:
    out = []
    for p in [proc] + proc.children(recursive=True):
        try:
            out += [c.laddr for c in p.net_connections(kind="inet") if c.status == "LISTEN"]
        except Exception:  # noqa: BLE001 - a process that has just gone
            pass
    return out


def _status(url) -> int:
    import urllib.error
    import urllib.request

    try:
        return urllib.request.urlopen(url, timeout=5).status
    except urllib.error.HTTPError as exc:
        return exc.code


def test_sweep_on_two_local_workers_gives_the_plain_runs(tiny, tmp_path, capsys, monkeypatch):
    """4 points (2 x a zipped pair) on 2 single-threaded workers: each point's probes.csv is
    the one `tibrick run` writes with the same overrides, the cluster listens on the
    loopback address only, and there is no dashboard."""
    import psutil

    seen = {}
    real = sweep._local_cluster

    def spy(workers, dashboard):
        cluster = real(workers, dashboard)
        cluster.wait_for_workers(workers, timeout=120)
        seen["workers"] = workers
        seen["listening"] = _listening(psutil.Process())
        seen["addresses"] = [cluster.scheduler_address] + list(cluster.scheduler_info["workers"])
        http = f"http://127.0.0.1:{cluster.scheduler.http_server.port}"
        seen["http"] = {path: _status(http + path) for path in ("/health", "/status", "/info/main/workers.html")}
        return cluster

    monkeypatch.setattr(sweep, "_local_cluster", spy)
    out = tmp_path / "sw"
    table = sweep.run(tiny, {"mortar.h": ["1.5e11", 2.22e11]},
                      zip={"excitation.0.omega": [8e4, 1.2e5], "excitation.0.amplitude": [1e-4, "2e-4"]},
                      out=out, workers=2)
    assert seen["workers"] == 2
    assert seen["listening"] and all(a.ip in ("127.0.0.1", "::1") for a in seen["listening"]), seen
    assert all(a.startswith("tcp://127.0.0.1:") for a in seen["addresses"])
    # Dask's HTTP server beside the scheduler: a health check, no dashboard, no pages
    assert seen["http"] == {"/health": 200, "/status": 404, "/info/main/workers.html": 404}
    assert not any(a.port == 8787 for a in seen["listening"])
    assert len(table) == 4 and table.n_failed == 0 and table.exit_status == 0
    assert [r["status"] for r in table] == ["ok"] * 4 and not any(r["resumed"] for r in table)
    workers = {r["worker"] for r in table}
    assert len(workers) == 2 and all(r["threads"] == 1 for r in table)   # 2 processes, one thread each
    assert str(os.getpid()) not in {w.split(":")[-1] for w in workers}
    # the table: one row per point, its overrides and the measured numbers
    cols, rows = rundir.read_sweep_csv(out)
    doc = rundir.read_sweep_json(out)
    assert cols == table.columns == doc["columns"] and len(rows) == 4 and doc["n_failed"] == 0
    for c in ("mortar.h", "excitation.0.omega", "excitation.0.amplitude", "n_bodies", "dt", "wall_s",
              "energy_max_rel_drift", "dissipated", "A.f_hz", "A.f_dof", "A.f_u1_hz", "A.f_u2_hz",
              "A.f_theta3_hz", "p_speed", "s_speed", "p_speed_theory"):
        assert c in cols, c
    np.testing.assert_array_equal(table.column("mortar.h"), [1.5e11, 1.5e11, 2.22e11, 2.22e11])
    np.testing.assert_array_equal(table.column("excitation.0.omega"), [8e4, 1.2e5, 8e4, 1.2e5])
    assert set(rundir.read_manifest(out)) == {"sweep.csv", "sweep.json"}
    for r in rows:
        summary = rundir.read_summary(r["run_dir"])
        assert r["n_bodies"] == summary["n_bodies"] and r["dt"] == summary["dt"]
        assert r["A.f_hz"] > 0 and r["A.f_dof"] in ("u1", "u2", "theta3")
    # every point is an ordinary run directory; its probes.csv is the plain run's
    for r in rows:
        sets = [f"mortar.h={r['mortar.h']!r}", f"excitation.0.omega={r['excitation.0.omega']!r}",
                f"excitation.0.amplitude={r['excitation.0.amplitude']!r}"]
        plain = tmp_path / "plain" / r["point"]
        rc, so, err = cli(capsys, "run", tiny, *[a for s in sets for a in ("--set", s)], "--out", plain, "--quiet")
        assert rc == 0, err
        a = (Path(r["run_dir"]) / "probes.csv").read_bytes()
        assert a == (plain / "probes.csv").read_bytes() and len(a.splitlines()) > 30, r["point"]
        sc = rundir.read_scene(r["run_dir"])
        assert sc.mortar.h == r["mortar.h"] and sc.output.dir == (out / r["point"]).as_posix()
    # a second run of the same sweep runs nothing
    again = sweep.run(tiny, {"mortar.h": ["1.5e11", 2.22e11]},
                      zip={"excitation.0.omega": [8e4, 1.2e5], "excitation.0.amplitude": [1e-4, "2e-4"]},
                      out=out, workers=2)
    assert all(r["resumed"] for r in again) and [r["A.f_hz"] for r in again] == [r["A.f_hz"] for r in rows]


def test_a_failing_point_is_recorded_and_the_others_finish(tiny, tmp_path, capsys):
    """On an existing scheduler (--scheduler): mortar.k x 100 makes time.dt = 8 us unstable
    there: that point exits 3, the sweep goes on and exits 5, with the count on stderr and
    in sweep.json."""
    import logging

    from dask.distributed import LocalCluster

    out = tmp_path / "sw"
    with LocalCluster(n_workers=2, threads_per_worker=1, host="127.0.0.1", dashboard_address="127.0.0.1:0",
                      silence_logs=logging.ERROR) as cluster:
        rc, so, err = cli(capsys, "sweep", tiny, "--set", "time.dt=8e-6", "--grid", "mortar.k=5.12e11,5.12e13",
                          "--out", out, "--scheduler", cluster.scheduler_address, "--json")
    assert rc == sweep.SOME_FAILED == 5, err
    doc = json.loads(so)                                        # stdout: exactly the one document
    assert doc == rundir.read_sweep_json(out) | {"wall_s": doc["wall_s"]}
    assert doc["n_failed"] == 1 and doc["n_ok"] == 1 and doc["exit_status"] == 5
    assert doc["scheduler"] == cluster.scheduler_address and doc["workers"] is None
    ok, bad = doc["points"]
    assert ok["status"] == "ok" and rundir.run_complete(ok["run_dir"])
    assert bad["status"] == "failed" and bad["exit_status"] == 3 and "dt_crit" in bad["message"]
    assert doc["failed"] == [{"point": bad["point"], "run_dir": bad["run_dir"], "exit_status": 3,
                              "message": bad["message"]}]
    assert not rundir.holds_files(bad["run_dir"])                # a failed run removes what it wrote
    assert "tibrick sweep: 1 of 2 point(s) failed" in err and bad["point"] in err and "Traceback" not in err
    # the worker's warnings come back, one line each, naming the point (p-speed 4e4 m/s)
    assert f"tibrick: warning: point {bad['point']}: {tiny}: mortar.k = 5.12e+13" in err
    assert "DeprecationWarning" not in err and "locale" not in err


def _start(argv, cwd):
    env = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
    return subprocess.Popen([sys.executable, "-m", "tibrick", *argv], cwd=cwd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, start_new_session=True)


def _finished(out):
    return [p for p in sorted(out.glob("p*")) if rundir.run_complete(p)]


def _wait_for(out, n, proc, timeout=240):
    """Until n points are finished (or the sweep ends)."""
    deadline = time.time() + timeout
    while time.time() < deadline and proc.poll() is None and len(_finished(out)) < n:
        time.sleep(0.05)


def test_a_killed_sweep_resumes_where_it_stopped(tiny, tmp_path):
    """Stop the sweep once its first point is done, with SIGTERM (exit 143, the table
    written, the rest pending), then again with SIGKILL of the whole process group
    (workers included, no table written); the rerun skips the finished points and
    completes the table."""
    out = tmp_path / "sw"
    grid = "excitation.0.omega=7e4,8e4,1e5,1.2e5"
    argv = ["sweep", str(tiny), "--grid", grid, "--out", str(out), "--workers", "1", "--quiet"]
    proc = _start(argv, tmp_path)
    try:
        _wait_for(out, 1, proc)
        os.kill(proc.pid, signal.SIGTERM)
        so, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 143, err.decode()[-2000:]
    assert "terminated" in err.decode() and so == b""
    doc = rundir.read_sweep_json(out)
    first = _finished(out)
    assert doc["exit_status"] == 143 and doc["complete"] is False and 1 <= len(first) < 4
    assert {r["point"] for r in doc["points"] if r["status"] == "ok"} == {p.name for p in first}
    assert doc["n_pending"] == 4 - len(first)

    proc = _start(argv, tmp_path)
    try:
        _wait_for(out, len(first) + 1, proc)
        finished = _finished(out)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()[-2000:]
    assert len(first) < len(finished) < 4
    stamps = {p.name: (p / "summary.json").stat().st_mtime_ns for p in finished}
    # a point killed in the middle of its run: what it wrote is in its manifest, no summary
    pending = [p for p in (out / n for n in sweep_names(grid, 4)) if not rundir.run_complete(p)]
    rundir.write_probes(pending[0], np.zeros(1), {"A": np.zeros((1, 3))})
    assert rundir.holds_files(pending[0]) and not rundir.run_complete(pending[0])

    table = sweep.run(tiny, [grid], out=out, workers=1)
    assert table.n_failed == 0 and table.n_pending == 0 and [r["status"] for r in table] == ["ok"] * 4
    assert {r["point"] for r in table if r["resumed"]} == set(stamps)
    assert {p.name: (p / "summary.json").stat().st_mtime_ns for p in finished} == stamps   # not run again
    assert all(rundir.run_complete(r["run_dir"]) for r in table)
    _, rows = rundir.read_sweep_csv(out)
    assert len(rows) == 4 and all(r["status"] == "ok" and r["A.f_hz"] for r in rows)
    assert rundir.read_sweep_json(out)["complete"] is True


def sweep_names(grid, n):
    axes = sweep.parse_axes([("grid", grid)])
    return [sweep.point_name(i, n, c) for i, c in enumerate(sweep._combinations(axes))]


# ------------------------------------------------------------------ examples/sweep_hk.py
def _example():
    import importlib.util

    spec = importlib.util.spec_from_file_location("sweep_hk", ROOT / "examples" / "sweep_hk.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_example_runs_tibrick_sweep(monkeypatch, tmp_path):
    """examples/sweep_hk.py is a `tibrick sweep` command over mortar.h (no loop of its own)."""
    ex = _example()
    calls = []
    monkeypatch.setattr(ex.subprocess, "run", lambda cmd, **kw: calls.append(cmd) or
                        subprocess.CompletedProcess(cmd, 0))
    assert ex.run_sweep(tmp_path / "hk", 2) == 0
    [cmd] = calls
    assert cmd[:4] == [sys.executable, "-m", "tibrick", "sweep"] and cmd[cmd.index("--workers") + 1] == "2"
    grid = cmd[cmd.index("--grid") + 1]
    axes = sweep.parse_axes([("grid", grid)])
    points = sweep.plan(cmd[4], axes, tmp_path / "hk")
    k = points[0].scene.mortar.k
    assert [p.scene.mortar.h / k for p in points] == pytest.approx([0.1, 0.2, 0.4336, 0.7, 1.0], rel=1e-3)
    assert all(len(p.scene.output.snapshots) == 2 and p.scene.pulses[0].dof == "u1" for p in points)


@pytest.mark.slow
def test_the_example_measures_the_theory(tmp_path):
    """The full example: 5 points, crest speeds within 3 % of the long-wave fronts."""
    ex = _example()
    assert ex.main(["--out", str(tmp_path / "hk"), "--workers", "2", "--plot", str(tmp_path / "hk.png")]) == 0
    _, rows = rundir.read_sweep_csv(tmp_path / "hk")
    assert len(rows) == 5 and (tmp_path / "hk.png").stat().st_size > 20_000
    for r in rows:
        assert r["p_speed"] == pytest.approx(r["p_speed_theory"], rel=0.03)
        assert r["s_speed"] == pytest.approx(r["s_speed_theory"], rel=0.03)
