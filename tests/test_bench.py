"""tibrick bench runs and its numbers are consistent (no timing assertions)."""
import math

import numpy as np
import pytest

from tibrick.bench import run_bench


def test_bench_structure_and_accuracy():
    res = run_bench(nx=24, ny=20, steps=20, e2e=False, side_reps=3, pairs=1)
    codes = [r["code"] for r in res["rows"]]
    assert codes[0].startswith("scipy") and len(codes) == 5
    assert codes[3:] == ["tibrick PDS assembled (f64)", "tibrick PDS triangles (f64)"]
    for r in res["rows"]:
        assert r["body_steps_per_s"] > 0 and r["vs_roofline"] > 0
    assert res["rows"][0]["vs_scipy"] == 1.0
    # the Taichi f64 path equals the scipy.sparse path; f32 to single precision
    assert res["rows"][1]["rel_diff_vs_scipy_f64"] < 1e-12
    assert res["rows"][2]["rel_diff_vs_scipy_f64"] < 1e-4
    # the two PDS kernels run the same operator; PDS differs from RBSM (another model) but not wildly
    pa, pt = res["rows"][3], res["rows"][4]
    assert abs(pa["rel_diff_vs_rbsm_f64"] - pt["rel_diff_vs_rbsm_f64"]) < 1e-9
    assert 0 < pa["rel_diff_vs_rbsm_f64"] < 1.0
    assert pa["step_cost_vs_rbsm_f64"] > 0 and pt["step_cost_vs_rbsm_f64"] > 0
    errs = [t["phase_err_at_omega_spin"] for t in res["speed_vs_error"]]
    assert errs == sorted(errs, reverse=True) and errs[-1] < 3e-3
    assert res["bandwidth_probe"]["bytes_per_body_step"] == 96
    for p, nbytes in (("f64", 96), ("f32", 48)):            # kernel, probe (and scipy) in turn
        sb = res["side_by_side"][p]
        assert sb["reps"] == 3 and sb["bytes_per_body_step"] == nbytes
        for key in ("kernel_body_steps_per_s", "probe_GB_per_s", "kernel_vs_roofline"):
            assert 0 < sb[key]["q25"] <= sb[key]["median"] <= sb[key]["q75"]
    assert res["side_by_side"]["f64"]["kernel_vs_scipy"]["median"] > 0 and "kernel_vs_scipy" not in \
        res["side_by_side"]["f32"]
    pr = res["f32_over_f64_pairs"]                           # f64 then f32 child processes, as neighbours
    assert len(pr["pairs"]) == 1 and pr["median"] == pytest.approx(
        pr["pairs"][0]["f64_s_per_step"] / pr["pairs"][0]["f32_s_per_step"])


def test_bench_end_to_end_rows():
    """``tibrick run`` in child processes (RBSM and PDS, default outputs): the rate from
    the difference of two runs, beside the kernel rate, and the fixed costs split
    from summary.json (the wall must hold the scene's probes: 1.9 m x 1.3 m)."""
    res = run_bench(nx=32, ny=42, steps=10, e2e_steps=(20, 60), e2e_first=False, e2e_repeats=2, side_reps=2)
    rows = {r["code"]: r for r in res["rows"]}
    e2e = [r for c, r in rows.items() if c.startswith("tibrick run end to end")]
    assert [r["code"] for r in e2e] == ["tibrick run end to end, RBSM (f64, default outputs)",
                                        "tibrick run end to end, PDS (f64, default outputs)"]
    for r, method in zip(e2e, ("rbsm", "pds")):
        assert r["steps"] == [20, 60]
        # on so small a wall the 40 steps' difference can drown in the machine's noise (then nan)
        e = res["end_to_end"][method]
        nb = e["n_bodies"]
        rates = []
        for pair in e["pairs"]:
            w0, w1 = pair["walls_s"]
            rates.append(40 * nb / (w1 - w0) if w1 > w0 else math.nan)
            assert pair["rate"] == pytest.approx(rates[-1], nan_ok=True)
        assert len(rates) == 2
        if not all(math.isnan(x) for x in rates):
            assert r["body_steps_per_s"] == pytest.approx(float(np.nanmedian(rates)))
        assert r["vs_kernel"] == pytest.approx(r["body_steps_per_s"] / rows[
            "tibrick RBSM (f64)" if method == "rbsm" else "tibrick PDS assembled (f64)"]["body_steps_per_s"], nan_ok=True)
    # PDS's step cost against RBSM's: per repeat (the methods' pairs are neighbours), then the median
    per = [a["rate"] / b["rate"] for a, b in zip(res["end_to_end"]["rbsm"]["pairs"], res["end_to_end"]["pds"]["pairs"])]
    assert e2e[1]["step_cost_vs_rbsm_f64_repeats"] == pytest.approx(per, nan_ok=True)
    assert e2e[1]["step_cost_vs_rbsm_f64"] == pytest.approx(float(np.nanmedian(per)), nan_ok=True)
    for method in ("rbsm", "pds"):
        warm = res["fixed_costs"][method]["warm"]
        parts = ("build_s", "dt_crit_s", "warmup_s", "write_s", "other_s")
        assert all(k in warm for k in parts) and warm["build_s"] > 0 and warm["write_s"] > 0
        named = sum(warm[k] for k in parts[:4])          # from the child's summary.json
        assert 0 < named < warm["wall_s"]                # parts of the run's own wall time
        assert warm["other_s"] == pytest.approx(warm["fixed_s"] - named, nan_ok=True)
        auto = res["fixed_costs"][method]["warm_auto"]           # the short run as a user runs it
        assert auto["steps_per_launch"] == 1 and auto["layout"] == "aos"
        assert 0 < auto["fixed_s"] < auto["wall_s"]
        assert auto["other_s"] == pytest.approx(auto["fixed_s"] - sum(auto[k] for k in parts[:4]))
        runs = res["fixed_costs"][method]["warm_auto_runs_fixed_s"]     # the measured runs, after an unmeasured one
        assert len(runs) == 4 and auto["fixed_s"] == sorted(runs)[2]       # 2 repeats x 2: the upper median run
        rates = res["fixed_costs"][method]["warm_auto_runs_body_steps_per_s"]           # each run's own phase
        assert len(rates) == 4 and all(v > 0 for v in rates)
    assert res["f32_over_f64"] > 0 and res["bandwidth_probe_f32"]["bytes_per_body_step"] == 48
