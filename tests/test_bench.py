"""``sfs bench``: the paper suite's numbers against the seed, its PNGs, the suites' output, and
the executors (serial, processes, dask) giving the same numbers. Only the tiny presets run here."""

from __future__ import annotations

import json
import subprocess
import sys
import types

import numpy as np
import pytest

from sfs import main
from sfs.bench import PLANNED, SUITES, Case, Suite, case_rng

SEED_FIG5 = {0.6: 0.0166, 0.8: 0.0354, 0.9: 0.0602, 0.95: 0.0906, 1.0: 0.3656}


def _bench(capsys, *argv):
    code = main(["bench", *argv])
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def _numbers(payload):
    """name -> results without the times (which differ from run to run)."""
    return {c["name"]: {k: v for k, v in c["result"].items() if "time" not in k}
            for c in payload["cases"]}


@pytest.fixture(scope="module")
def paper(tmp_path_factory):
    out = tmp_path_factory.mktemp("paper")
    from sfs.bench import run_suite

    payload = run_suite("paper", preset="tiny", out_dir=out)
    return payload, out


def test_paper_numbers_match_the_seed(paper):
    payload, _ = paper
    r = {c["name"]: c["result"] for c in payload["cases"]}
    assert payload["errors"] == 0
    # (i) Lambert within 5% below about 50 degrees (51.7 at the full preset's resolution)
    assert 50.0 <= r["lambert_validity"]["tol_5pct_deg"] <= 53.0
    # Fig. 6a/b: the maximum at theta_r ~ 65 degrees, ~10% of the radius from the contour
    c90 = r["fig6_cylinder"]["light_90"]
    assert c90["theta_r_deg"] == pytest.approx(64.17, abs=0.05)
    assert c90["theta_i_deg"] + c90["theta_r_deg"] == pytest.approx(90.0, abs=1e-6)
    assert c90["contour_distance_radii"] == pytest.approx(0.0999, abs=5e-4)
    assert c90["lambert_contour_distance_radii"] == pytest.approx(0.0, abs=1e-6)
    # Fig. 6c: near -50 degrees instead of Lambert's -60
    assert r["fig6_cylinder"]["light_60"]["orientation_deg"] == pytest.approx(-51.57, abs=0.05)
    assert r["fig6_cylinder"]["light_60"]["lambert_orientation_deg"] == pytest.approx(-60, abs=1e-3)
    # Fig. 5: rho(p) for n = 1.7 (docs/reflectance.md: 0.017 ... 0.366, inside the axis 0-0.4)
    rho = dict(zip(r["fig5_albedo"]["p"], r["fig5_albedo"]["rho"], strict=True))
    for p, value in SEED_FIG5.items():
        assert rho[p] == pytest.approx(value, abs=1e-4)
    assert np.all(np.diff(r["fig5_albedo"]["rho"]) > 0) and max(rho.values()) < 0.4
    # Figs. 3 and 4: Wolff falls below Lambert at large incidence and emittance angles
    assert r["fig3_incidence"]["wolff_over_lambert"]["80"] < 0.75
    assert r["fig4_emittance"]["wolff_over_lambert"]["80"] < 0.75
    assert r["fig3_incidence"]["wolff_over_lambert"]["30"] > 0.97
    # Figs. 7/8: a wider shadow band than Lambert's; the brightest point ~10% in from the contour
    s = r["fig7_8_sphere"]
    assert s["wolff"]["band_below_10pct_radii"] > 1.3 * s["lambert"]["band_below_10pct_radii"]
    assert s["wolff"]["peak_from_contour_radii"] == pytest.approx(0.1, abs=0.02)
    assert s["lambert"]["peak_from_contour_radii"] < 0.03
    # the model's energy check at p = 1 (README: ratio 1.0104)
    assert r["energy_p1"]["ratio"] == pytest.approx(1.0104, abs=1e-4)


def test_paper_pngs_are_written_and_not_blank(paper):
    import matplotlib.image as mpimg

    payload, out = paper
    names = {"fig3_incidence", "fig4_emittance", "fig5_albedo", "fig6_cylinder", "fig7_sphere",
             "fig8_isophotes", "lambert_validity"}
    assert {p.stem for p in (out / "paper").glob("*.png")} == names
    assert sorted(payload["files"]) == sorted(str(out / "paper" / f"{n}.png") for n in names)
    for n in names:
        img = mpimg.imread(out / "paper" / f"{n}.png")
        assert img.ndim == 3 and img.shape[0] >= 400 and img.shape[1] >= 550, n
        assert img[..., :3].std() > 0.05, f"{n} looks blank"
    assert mpimg.imread(out / "paper" / "fig6_cylinder.png").shape[:2] == (720, 960)


def test_paper_table_on_stdout_json_in_out_dir(tmp_path, capsys):
    code, out, err = _bench(capsys, "--suite", "paper", "--tiny", "--out", str(tmp_path))
    assert code == 0
    assert out.startswith("## paper") and "| claim | seed | this library |" in out
    assert "about 50 deg" in out and "[paper 7/7]" in err and "wrote" in err
    doc = json.loads((tmp_path / "paper.json").read_text())
    meta = doc["metadata"]
    assert {"commit", "versions", "machine", "seed", "date"} <= set(meta)
    assert meta["versions"]["matplotlib"] and meta["machine"]["cpus"] >= 1
    assert doc["parameters"]["preset"] == "tiny" and doc["parameters"]["seed"] == 0
    assert all("params" in c and "result" in c for c in doc["cases"])


def test_json_on_stdout_and_quiet(capsys):
    code, out, err = _bench(capsys, "--suite", "sfs", "--tiny", "--json", "--quiet",
                            "--seed", "5")
    assert code == 0 and err == ""
    doc = json.loads(out)
    assert doc["suite"] == "sfs" and doc["metadata"]["seed"] == 5
    (case,) = doc["cases"]
    assert case["result"]["success"] and case["result"]["mean_deg"] < 6


def _tiny_ps_and_integration(capsys, *extra):
    payloads = []
    for suite in ("ps", "integration"):
        code, out, _ = _bench(capsys, "--suite", suite, "--tiny", "--json", "--quiet", "--seed",
                              "7", *extra)
        assert code == 0
        payloads.append(json.loads(out))
    return payloads


@pytest.fixture(scope="module")
def serial():
    from sfs.bench import run_suite

    return [run_suite(s, preset="tiny", seed=7) for s in ("ps", "integration")]


def test_workers_give_the_same_numbers_as_serial(serial, capsys):
    parallel = _tiny_ps_and_integration(capsys, "--workers", "2")
    for a, b in zip(serial, parallel, strict=True):
        assert _numbers(a) == _numbers(b)
        assert [c["name"] for c in a["cases"]] == [c["name"] for c in b["cases"]]
    assert parallel[0]["parameters"]["workers"] == 2


def test_dask_gives_the_same_numbers_as_serial(serial, capsys):
    pytest.importorskip("distributed")
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, processes=False, threads_per_worker=1,
                      dashboard_address=None) as cluster:
        got = _tiny_ps_and_integration(capsys, "--executor", "dask", "--scheduler",
                                       cluster.scheduler_address)
    for a, b in zip(serial, got, strict=True):
        assert _numbers(a) == _numbers(b)


def test_noise_follows_the_seed_and_the_case_not_the_order():
    a = case_rng(3, {"scene": "sphere", "noise": 0.01}).standard_normal(4)
    b = case_rng(3, {"noise": 0.01, "scene": "sphere"}).standard_normal(4)
    c = case_rng(4, {"scene": "sphere", "noise": 0.01}).standard_normal(4)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    # cases that differ only in the method see the same noise
    x = Case("a", None, {"scene": "s", "method": "lstsq"}, rng_keys=("scene",))
    y = Case("b", None, {"scene": "s", "method": "l1"}, rng_keys=("scene",))
    np.testing.assert_array_equal(x.rng(1).random(3), y.rng(1).random(3))


def test_missing_dask_is_bad_input_naming_the_extra(capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    code, _, err = _bench(capsys, "--suite", "integration", "--tiny", "--executor", "dask")
    assert code == 1
    (line,) = err.strip().splitlines()
    assert "sfs-reflectance[dask]" in line


@pytest.mark.parametrize("argv, match", [
    (["--suite", "future"], "not available yet"),
    (["--suite", "bogus"], "unknown suite 'bogus'"),
    (["--images"], "--images needs --out"),
    (["--scheduler", "tcp://127.0.0.1:1"], "--scheduler goes with --executor dask"),
    (["--workers", "0"], "--workers must be at least 1"),
    (["--executor", "spark"], "invalid choice"),
    (["--quick", "--tiny"], "not allowed with"),
])
def test_bad_input(argv, match, capsys, monkeypatch):
    import sfs.bench as bench

    monkeypatch.setitem(bench.PLANNED, "future", "the future suite is not available yet")
    code, out, err = _bench(capsys, *argv)
    assert code == 1 and out == ""
    (line,) = err.strip().splitlines()
    assert match in line


def _failing(params, rng, arrays):
    raise RuntimeError("did not converge")


def _fine(params, rng, arrays):
    return {"value": float(rng.random())}


def test_a_new_suite_is_one_module_and_one_entry_and_failures_exit_2(monkeypatch, capsys):
    mod = types.ModuleType("_fake_suite")
    mod.SUITE = Suite("fake", "a test suite", lambda preset: [
        Case("ok", _fine, {"k": 1}), Case("bad", _failing, {"k": 2})],
        columns=(("case", "name", ""), ("value", "value", ".3f")))
    monkeypatch.setitem(sys.modules, "_fake_suite", mod)
    monkeypatch.setitem(SUITES, "fake", "_fake_suite")
    code, out, err = _bench(capsys, "--suite", "fake", "--tiny")
    assert code == 2
    assert "| ok |" in out and "| bad | error |" in out
    assert "1 case(s) failed" in err and "RuntimeError: did not converge" in err
    assert "Traceback" not in err


def test_all_runs_the_suites_that_exist(capsys, monkeypatch):
    import sfs.bench as bench

    assert "contour" in SUITES and not PLANNED
    seen = []
    monkeypatch.setattr(bench, "run_cases", lambda cases, **kw: seen.append(len(cases)) or
                        [{"case_time_s": 0.0} for _ in cases])
    code, out, _ = _bench(capsys, "--suite", "all", "--tiny", "--json", "--quiet")
    doc = json.loads(out)
    assert code == 0 and doc["suite"] == "all"
    assert [p["suite"] for p in doc["suites"]] == list(SUITES) and len(seen) == len(SUITES)


def test_images_per_case(tmp_path, capsys):
    import matplotlib.image as mpimg

    code, _, _ = _bench(capsys, "--suite", "integration", "--tiny", "--out", str(tmp_path),
                        "--images", "--quiet")
    assert code == 0
    pngs = sorted((tmp_path / "integration").glob("*.png"))
    assert len(pngs) == 6 and pngs[0].name.endswith("_depth_error.png")
    assert mpimg.imread(pngs[0])[..., :3].std() > 0.05
    doc = json.loads((tmp_path / "integration.json").read_text())
    assert len(doc["files"]) == 6 and "_arrays" not in json.dumps(doc)


def test_bench_subprocess(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "sfs.cli", "bench", "--suite", "paper",
                           "--tiny", "--out", str(tmp_path)], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "| claim | seed | this library |" in proc.stdout and "[paper" not in proc.stdout
    assert (tmp_path / "paper.json").is_file() and (tmp_path / "paper" / "fig8_isophotes.png")\
        .is_file()
    proc = subprocess.run([sys.executable, "-m", "sfs.cli", "bench", "--suite", "contour",
                           "--tiny", "--json", "--quiet"], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    sphere = next(c for c in doc["cases"] if c["params"]["scene"] == "sphere")
    assert sphere["result"]["refined_px"] < 0.1 < sphere["result"]["iso_50pct_px"]


def test_full_presets_add_the_real_data_cases_when_the_data_is_there(monkeypatch, tmp_path):
    import sfs.bench as bench

    monkeypatch.setattr(bench, "run_cases", lambda cases, **kw: [{"case_time_s": 0.0}
                                                                 for _ in cases])
    without = bench.run_suite("ps", preset="full", data=None)
    assert without["skipped"] == ["real-data cases (DiLiGenT): no data found (set SFS_DATA)"]
    assert all(c["params"].get("object") is None for c in without["cases"])
    with_data = bench.run_suite("ps", preset="full", data=tmp_path)
    assert with_data["skipped"] == [] and len(with_data["cases"]) > len(without["cases"])
    assert {c["params"].get("object") for c in with_data["cases"]} >= {None, "ball", "cat", "pot1"}
    assert bench.run_suite("ps", preset="quick", data=tmp_path)["skipped"] == []
