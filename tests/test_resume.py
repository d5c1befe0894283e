"""Issue 9 (part A): checkpoint and bit-identical resume, nothing lost on interruption,
the blow-up watchdog, determinism.

The runs are real ``python -m tibrick run`` processes where a signal matters (SIGKILL,
SIGINT, SIGTERM); the files of a resumed run are compared byte for byte with those of
the same run never stopped.  The scene is small (980 bricks, a short pulse) so that each
run is a few seconds, most of it Taichi loading its kernels.
"""
import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tibrick import rundir
from tibrick.cli import main

ROOT = Path(__file__).resolve().parents[1]
ENV = dict(os.environ, PYTHONPATH=str(ROOT), MPLBACKEND="Agg")

SCENE = """\
[scene]
name = "resume-small"
method = "{method}"
precision = "f64"

[wall]
pattern = "running_bond"
nx = 24
ny = 40
edges = "straight"

[brick]
length = 0.060
height = 0.030
thickness = 0.040
density = 1850.0

[mortar]
k = 5.12e11
h = 2.22e11

[[excitation]]
kind = "pulse"
at = "center"
dof = "u2"
amplitude = 0.002
omega = 2.0e5

[analysis]
strips = ["horizontal", "vertical"]
strip_width = 3
every = 5

[time]
t_end = {t_end}
dt = {dt}

[output]
every = 8
snapshots = [4.0e-4, {t_snap}]
fields = ["umag"]
checkpoint_every = {ck}

[[output.probe]]
name = "A"
at = [0.0, 0.3]

[[output.probe]]
name = "B"
at = [0.4, 0.0]
"""
#: dt_crit of SCENE (rbsm; Lanczos, seeded): the watchdog cases set dt from it
DT_CRIT = 8.866997280217686e-06
COMPARED = ("energy.csv", "probes.csv", "strips.npz")
CH4 = str(ROOT / "scenes" / "thesis_ch4_small.toml")


def scene_file(tmp_path, method="rbsm", t_end=0.015, dt='"auto"', ck=300, t_snap=None, name="s.toml"):
    f = tmp_path / name
    f.write_text(SCENE.format(method=method, t_end=t_end, dt=dt, ck=ck, t_snap=t_snap or 0.75 * t_end))
    return f


def tibrick(*args, **kw):
    return subprocess.Popen([sys.executable, "-m", "tibrick", *map(str, args)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=ENV, **kw)


def finish(p, timeout=300):
    out, err = p.communicate(timeout=timeout)
    return p.returncode, out, err


def wait_for(path: Path, p, timeout=120.0):
    t0 = time.monotonic()
    while not path.is_file():
        assert p.poll() is None, f"the run ended first: {p.communicate()}"
        assert time.monotonic() - t0 < timeout, "no checkpoint in time"
        time.sleep(0.02)


def assert_same_files(a: Path, b: Path):
    names = list(COMPARED) + [f"snapshots/{p.name}" for p in sorted((a / "snapshots").glob("*.npz"))]
    assert len(names) > len(COMPARED)
    for n in names:
        assert (a / n).read_bytes() == (b / n).read_bytes(), n


def assert_valid(run_dir: Path, temps_ok=False):
    """Every file the manifest lists is there and reads; no temporary file anywhere
    (``temps_ok``: a process killed while writing may leave one, never under a final name)."""
    files = rundir.read_manifest(run_dir)
    assert files
    for f in files:
        p = run_dir / f
        assert p.is_file(), f
        if p.suffix == ".npz":
            with np.load(p) as z:
                assert z.files
        elif p.suffix == ".csv":
            assert p.read_text().splitlines()[0].startswith("t,")
        elif p.suffix == ".json":
            json.loads(p.read_text())
    temps = [p for p in run_dir.rglob("*") if ".tmp" in p.name]
    assert temps_ok or not temps, temps
    assert all(p.name.startswith(".") for p in temps), temps


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The run never stopped, with the same checkpoints (the same chunk boundaries); in
    this process, through cli.main."""
    d = tmp_path_factory.mktemp("ref")
    f = scene_file(d)
    assert main(["run", str(f), "--out", str(d / "run"), "--quiet", "--arch", "cpu"]) == 0
    s = json.loads((d / "run" / "summary.json").read_text())
    assert s["status"] == "complete" and s["resumed_from"] == [] and s["checkpoint_every"] == 300
    assert not (d / "run" / "checkpoint").exists()          # removed once the run is complete
    return d / "run"


def test_sigkill_then_resume_is_bit_identical(tmp_path, reference):
    f = scene_file(tmp_path)
    run = tmp_path / "run"
    p = tibrick("run", f, "--out", run, "--quiet", "--arch", "cpu", cwd=tmp_path)
    wait_for(run / rundir.CHECKPOINT_FILE, p)
    p.send_signal(signal.SIGKILL)
    p.communicate(timeout=60)
    assert p.returncode == -signal.SIGKILL
    assert not (run / "summary.json").exists()           # killed mid-run
    assert_valid(run, temps_ok=True)                      # what it wrote is whole
    _, meta = rundir.read_checkpoint(run)
    assert 0 < meta["step"] < meta["n_steps"] and meta["step"] % 300 == 0
    rc, out, err = finish(tibrick("run", "--resume", run, "--quiet", cwd=tmp_path))   # a real process again
    assert rc == 0, err
    assert out.strip() == str(run)
    s = json.loads((run / "summary.json").read_text())
    assert s["status"] == "complete" and s["resumed_from"] == [meta["step"]]
    assert_same_files(reference, run)
    assert_valid(run)
    # a complete run has nothing to resume
    assert main(["run", "--resume", str(run)]) == 2


@pytest.mark.parametrize("sig, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_sigint_sigterm_stop_with_a_checkpoint_and_resume(tmp_path, reference, sig, status):
    f = scene_file(tmp_path)
    run = tmp_path / "run"
    p = tibrick("run", f, "--out", run, "--quiet", "--arch", "cpu", cwd=tmp_path)
    wait_for(run / rundir.CHECKPOINT_FILE, p)
    p.send_signal(sig)
    rc, out, err = finish(p)
    assert rc == status, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"tibrick run: interrupted: {signal.Signals(sig).name} at step ")
    assert f"tibrick run --resume {run}" in lines[0]
    s = json.loads((run / "summary.json").read_text())
    assert s["status"] == "interrupted" and s["signal"] == signal.Signals(sig).name
    assert rundir.run_status(run) == "interrupted" and not rundir.run_complete(run)
    _, meta = rundir.read_checkpoint(run)
    assert meta["step"] == s["step"] and 0 < s["step"] < s["n_steps"]   # the stop's own checkpoint
    assert_valid(run)
    e = rundir.read_energy(run)                           # the records so far are written too
    assert e["t"][-1] <= s["t"] * (1 + 1e-9) and len(e["t"]) > 10
    assert main(["run", "--resume", str(run), "--quiet", "--arch", "cpu"]) == 0      # in this process
    assert json.loads((run / "summary.json").read_text())["resumed_from"] == [s["step"]]
    assert_same_files(reference, run)


def test_sigterm_on_the_parallel_path_resumes_the_same_files(tmp_path, monkeypatch):
    """The parallel step kernels, where the probes' and strips' samples are taken in the
    energy step's launch (reserved rows, filled by the next launch): SIGTERM while the
    first checkpoint is written, resumed, and the same files as the run never stopped
    (no checkpoint holds a reserved row)."""
    from tibrick.errors import Interrupted
    from tibrick.sim import plan
    from tibrick.sim import run as simulate

    monkeypatch.setattr(plan, "SERIAL_BELOW", 0)
    f = scene_file(tmp_path, t_end=0.004, ck=100, t_snap=0.003)
    ref = simulate.run(str(f), tmp_path / "ref", quiet=True, render=False)
    assert ref.summary["status"] == "complete"
    stopped = tmp_path / "stopped"
    real = rundir.write_checkpoint
    calls = []

    def term_at_first(run_dir, arrays, meta):
        real(run_dir, arrays, meta)
        calls.append(meta["step"])
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(rundir, "write_checkpoint", term_at_first)
    with pytest.raises(Interrupted):
        simulate.run(str(f), stopped, quiet=True, render=False, handle_signals=True)
    monkeypatch.setattr(rundir, "write_checkpoint", real)
    assert calls[0] == 100 and 100 < calls[1] < 200
    res = simulate.resume(stopped, render=False)
    assert res.summary["resumed_from"] == [calls[1]]
    assert_same_files(tmp_path / "ref", stopped)


@pytest.mark.slow
def test_resume_pds(tmp_path, monkeypatch):
    """PDS-FEM: SIGTERM in-process, resumed, and the same files as the run never stopped."""
    from tibrick.errors import Interrupted
    from tibrick.sim import run as simulate

    f = scene_file(tmp_path, method="pds", t_end=0.004, ck=100, t_snap=0.003)
    ref = simulate.run(str(f), tmp_path / "ref", quiet=True, render=False)
    assert ref.summary["status"] == "complete" and ref.summary["method"] == "pds"
    stopped = tmp_path / "stopped"
    real = rundir.write_checkpoint
    calls = []

    def term_at_first(run_dir, arrays, meta):           # SIGTERM arrives while the first checkpoint is written
        real(run_dir, arrays, meta)
        calls.append(meta["step"])
        if len(calls) == 1:
            os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(rundir, "write_checkpoint", term_at_first)
    with pytest.raises(Interrupted) as exc:
        simulate.run(str(f), stopped, quiet=True, render=False, handle_signals=True)
    monkeypatch.setattr(rundir, "write_checkpoint", real)
    assert exc.value.exit_status == 143
    assert calls[0] == 100 and 100 < calls[1] <= 108            # stopped at the next chunk boundary
    assert rundir.run_status(stopped) == "interrupted"
    assert signal.getsignal(signal.SIGTERM) is signal.SIG_DFL   # the handler is gone again
    res = simulate.resume(stopped, render=False)
    assert res.summary["resumed_from"] == [calls[1]]
    assert_same_files(tmp_path / "ref", stopped)


# ------------------------------------------------------------------------ the watchdog
def test_watchdog_catches_a_forced_unstable_dt(tmp_path, capsys):
    """dt = 1.001 dt_crit with --force: exit 3, one line with the step, t, dt/dt_crit and
    the body; the last good state is a snapshot in the run directory."""
    f = scene_file(tmp_path, t_end=0.02, dt=repr(1.001 * DT_CRIT), ck=0)
    rc = main(["run", str(f), "--out", str(tmp_path / "no"), "--quiet", "--arch", "cpu"])
    err = capsys.readouterr().err
    assert rc == 3 and "is above dt_crit" in err and "--force" in err
    assert not (tmp_path / "no").exists()                  # refused before any step: nothing left
    run = tmp_path / "run"
    rc = main(["run", str(f), "--out", str(run), "--quiet", "--arch", "cpu", "--force"])
    out, err = capsys.readouterr()
    lines = err.strip().splitlines()
    assert rc == 3 and out == "", err
    assert len(lines) in (1, 2) and all("--force" in ln for ln in lines[:-1]), err   # the warning, unless pytest took it
    line = lines[-1]
    assert line.startswith(f"tibrick run: numerical failure: {f}: the run blew up at step "), line
    step = int(line.split("at step ")[1].split()[0])
    ratio = float(line.split(" x dt_crit")[0].split(" = ")[-1])
    assert 1.0 < ratio <= 1.001 and "above the watchdog's bound" in line and "at body #" in line
    good = line.split("written to ")[1]
    snap = rundir.read_snapshot(good)
    assert np.isfinite(snap["u"]).all() and np.isfinite(snap["v"]).all()
    assert Path(good).parent == run / "snapshots"
    good_step = int(line.split("the last good state is step ")[1].split()[0])
    assert step - 64 <= good_step < step
    assert step < 2000                                     # caught long before the values overflow
    assert not (run / "summary.json").exists()
    assert_valid(run)


def test_dt_just_below_dt_crit_stays_bounded(tmp_path):
    """dt = 0.999 dt_crit: 1,500 steps, the watchdog stays quiet and the energy stays near
    what the pulse put in."""
    from tibrick.sim import run as simulate

    f = scene_file(tmp_path, t_end=0.0135, dt=repr(0.999 * DT_CRIT), ck=0)
    res = simulate.run(str(f), tmp_path / "run", quiet=True, render=False)
    s = res.summary
    assert 0.998 < s["dt"] / s["dt_crit"] < 1.0 and s["n_steps"] > 1500
    wd = s["watchdog"]
    assert wd["checks"] >= s["n_steps"] // 64 and wd["energy_in"] > 0
    bal = res.energy["total"] + res.energy["dissipated"]
    after = res.energy["t"] >= s["pulse_end"]
    assert np.abs(bal[after] / wd["energy_in"] - 1).max() < 0.1          # bounded, no growth
    late = bal[after][-len(bal[after]) // 4:]
    assert abs(late.mean() / wd["energy_in"] - 1) < 0.1


def _short(scene, n_steps=200):
    """A shipped scene cut to about ``n_steps`` steps, with nothing drawn."""
    from tibrick.sim.system import from_scene

    dtc = from_scene(scene).system.dt_crit()
    dt = dtc * scene.time.dt_safety if scene.time.dt == "auto" else float(scene.time.dt)
    return scene.replace(time={"t_end": n_steps * dt},
                         output={"snapshots": [], "fields": ["umag", "theta3"], "animation": "none",
                                 "overlay_fronts": True, "vtk": False, "frames": 40},
                         analysis=None)


@pytest.mark.slow
@pytest.mark.parametrize("path", sorted((ROOT / "scenes").glob("*.toml")), ids=lambda p: p.stem)
def test_watchdog_is_quiet_on_the_shipped_scenes(path):
    from tibrick.scene import load
    from tibrick.sim import run as simulate

    scene = _short(load(path))
    res = simulate.run(scene, write=False, quiet=True, render=False)
    assert res.summary["watchdog"]["checks"] >= 2


# ------------------------------------------------------------------------ nothing lost
def test_full_disk_gives_one_line_and_no_half_file(tmp_path, capsys, monkeypatch):
    f = scene_file(tmp_path, t_end=0.001, ck=50, t_snap=0.0008)
    real = np.savez

    def full(file, *a, **k):
        file.write(b"PK\x03\x04 half")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez", full)            # the first snapshot (or checkpoint) fills the disk
    run = tmp_path / "run"
    rc = main(["run", str(f), "--out", str(run), "--quiet", "--arch", "cpu"])
    out, err = capsys.readouterr()
    assert rc == 2 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(f"tibrick run: error: {run}: cannot write") and "errno 28" in lines[0], lines[0]
    assert "No space left on device" in lines[0] and "--resume" in lines[0]
    assert not [p for p in run.rglob("*.npz")]           # no half-written file under a final name
    assert_valid(run)
    # the same through the Python API: InputError, and the directory keeps what was whole
    monkeypatch.setattr(np, "savez", real)
    real_txt = np.savetxt

    def full_txt(fh, *a, **k):
        fh.write("t,half")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savetxt", full_txt)
    from tibrick.errors import InputError
    from tibrick.sim import run as simulate

    with pytest.raises(InputError, match="errno 28"):
        simulate.run(str(f), tmp_path / "api", quiet=True, render=False)
    monkeypatch.setattr(np, "savetxt", real_txt)
    assert not (tmp_path / "api" / "energy.csv").exists()
    assert list((tmp_path / "api" / "snapshots").glob("*.npz"))          # written before the disk filled
    assert_valid(tmp_path / "api")


@pytest.mark.parametrize("argv, fragment", [
    (["--checkpoint-every", "-3"], "--checkpoint-every -3: must be an integer >= 0"),
    (["--set", "output.checkpoint_every=-1"], "output.checkpoint_every = -1 (from --set): must be an integer >= 0"),
    (["--set", "output.checkpoint_every=1.5"], "output.checkpoint_every = 1.5 (from --set): must be an integer"),
    (["--set", 'output.checkpoint_every="10"'], "output.checkpoint_every"),
])
def test_checkpoint_every_is_checked(tmp_path, capsys, argv, fragment):
    f = scene_file(tmp_path)
    rc = main(["run", str(f), "--out", str(tmp_path / "r"), *argv])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and fragment in err, err
    assert not (tmp_path / "r").exists()


def test_resume_refusals(tmp_path, capsys):
    f = scene_file(tmp_path)
    cases = [(["run", "--resume", str(tmp_path / "nothing")], "no such directory"),
             (["run", str(f), "--resume", str(tmp_path)], "SCENE cannot be given with --resume"),
             (["run", "--resume", str(tmp_path), "--set", "wall.nx=3"], "--set cannot be given with --resume"),
             (["run"], "SCENE (or --resume RUN_DIR)")]
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "scene.toml").write_text(f.read_text())
    cases.append((["run", "--resume", str(tmp_path / "r")], "no checkpoint/state.npz: nothing to resume from"))
    for argv, fragment in cases:
        rc = main(argv)
        err = capsys.readouterr().err
        assert rc == 2 and len(err.strip().splitlines()) == 1 and fragment in err, (argv, err)


# ------------------------------------------------------------------------ determinism
DETERMINISM = """
import sys
from tibrick import runtime
runtime.init(arch="cpu", threads=int(sys.argv[2]))
from tibrick.sim import integrator, plan, run
from tibrick.sim.system import from_scene
plan.SERIAL_BELOW = 0                          # the parallel step kernels, not the serial one
for out in sys.argv[3].split(","):             # one run per directory: "run twice" in one process
    run.run(sys.argv[1], out, quiet=True, render=False)
# the energy sums of a 1,620-body wall (the ch.4 bricks), 30 times: an atomic sum over 2 threads gave two
# different values in 30 calls (and others than 1 thread) before the reductions were made serial
from tibrick.scene import load
s = from_scene(load(sys.argv[4], ["wall.nx=40", "wall.ny=40", "time.t_end=2e-4", "output.snapshots=[1e-4]"]))
sim = integrator.Integrator(s.system, 0.5 * s.system.dt_crit())
sim.serial_reduce = sim.serial_reduce and len(sys.argv) < 6       # a 5th argument: the atomic sums, to see them differ
sim.set_state(s.u0)
sim.advance(100)
print(sorted({(e["total"].hex(), e["potential"].hex()) for e in (sim.energy() for _ in range(30))}))
"""


def test_identical_files_run_twice_and_on_1_or_2_threads(tmp_path):
    """The parallel kernels (forced on a small wall) give byte-identical probes, energies,
    strips and snapshots, run twice on 2 threads and on 1 thread; and the energy of a
    wall has the same bits on every call and on 1 or 2 threads."""
    f = scene_file(tmp_path, t_end=0.002, ck=0, t_snap=0.0015)
    runs = ((2, f"{tmp_path / 'a'},{tmp_path / 'b'}"), (1, str(tmp_path / "c")))
    procs = [subprocess.Popen([sys.executable, "-c", DETERMINISM, str(f), str(n), dirs, CH4],
                              env=ENV, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
             for n, dirs in runs]
    outs = []
    for p in procs:
        out, err = p.communicate(timeout=600)
        assert p.returncode == 0, err
        outs.append(out.strip())
    assert_same_files(tmp_path / "a", tmp_path / "b")
    assert_same_files(tmp_path / "a", tmp_path / "c")
    assert outs[0] == outs[1] and outs[0].count("0x") == 2, outs
