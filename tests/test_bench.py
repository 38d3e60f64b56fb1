"""The benchmark harness and its drivers: configurations, medians and speed-ups, costs, files,
tiny real runs of every preset's code path, and the profiling drivers' arguments."""

import csv
import importlib.util
import json
import re
from pathlib import Path

import pytest

import lfdvr.bench
from lfdvr.backends import cuda
from lfdvr.bench import presets, report, run_bench
from lfdvr.bench.presets import PRESETS, RENDERERS, Study
from lfdvr.bench.runner import COSTS, VolumeSource, run_studies, save_volume
from lfdvr.cli import main

ROOT = Path(__file__).resolve().parent.parent


def _driver(name):
    """A profiling driver of profiling/ (scripts, not a package) as a module."""
    path = ROOT / "profiling" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(f"profiling_{name}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_presets_are_valid_and_reproduce_the_paper_grid():
    for name, studies in PRESETS.items():
        for s in studies:
            assert s.run_count() > 0, (name, s.name)
            assert len(set(s.orbit_positions())) == len(s.orbit_positions())
    paper = PRESETS["paper"][0]
    assert paper.views == ((1, 1), (2, 2), (4, 4), (8, 8), (16, 16), (32, 32))
    assert paper.totals == (1024, 2048, 4096) and paper.shading == (False, True)
    assert paper.orbit_positions() == list(range(50))
    assert {16, 32, 64, 128, 256, 512, "auto"} == set(paper.bricks)
    headline = next(s for s in PRESETS["cpu"] if s.name == "headline")
    assert (headline.size, headline.views, headline.totals) == (512, ((32, 32),), (1024,))
    with pytest.raises(ValueError, match="unknown preset"):
        presets.preset("nope")


def test_renderer_runs_interleave_every_brick_size():
    s = Study(
        "x",
        size=8,
        views=((2, 2),),
        totals=(16,),
        bricks=(8, "auto"),
        renderers=("naive", "bricked", "bricked-paper"),
        paper_bricks=(4,),
    )
    assert s.renderer_runs() == [
        ("naive", None),
        ("bricked", 8),
        ("bricked", "auto"),
        ("bricked-paper", 4),
    ]
    with pytest.raises(ValueError, match="unknown renderer"):
        Study("x", 8, ((1, 1),), (8,), (8,), renderers=("fast",)).renderer_runs()


def _row(renderer, t, brick=None, rep=0, **kw):
    r = dict(
        study="s",
        dims="8x8x8",
        dtype="float32",
        views="2x2",
        view_count=4,
        total=64,
        view_size="32x32",
        shading=False,
        renderer=renderer,
        brick_request=brick,
        brick=brick,
        rep=rep,
        t_total=t,
        samples=100,
        samples_per_s=100 / t,
        samples_per_voxel=0.2,
        pixels=4096,
    )
    for k in ("t_ess", "t_order", "t_lists", "t_minimise", "t_transfer", "t_render", "t_composite"):
        r[k] = t / 7
    for k in ("bricks", "nonempty_bricks", "sub_buffers", "sub_buffer_bytes", "pool_bytes"):
        r[k] = 1
    r.update(dict.fromkeys(COSTS), core_ns_per_sample=2 * t)
    r.update(kw)
    return r


def test_summary_takes_medians_and_speedups_at_the_same_configuration():
    rows = [_row("octree", t, rep=i) for i, t in enumerate((4.0, 6.0, 100.0))]
    rows += [_row("naive", t, rep=i) for i, t in enumerate((9.0, 12.0, 10.0))]
    rows += [_row("bricked", t, brick=8, rep=i) for i, t in enumerate((2.0, 1.0, 3.0))]
    rows += [_row("bricked", t, brick=16, rep=i) for i, t in enumerate((2.5, 2.5, 2.5))]
    rows.append(_row("bricked", 1.0, brick=32, error="MemoryError: too big"))
    summary = {(s["renderer"], s["brick"]): s for s in report.summarise(rows)}
    assert summary[("octree", None)]["t_total"] == 6.0  # the median, not the mean
    assert summary[("octree", None)]["core_ns_per_sample"] == 12.0
    assert summary[("octree", None)]["ess_gbs"] is None  # no run had it
    assert summary[("bricked", 8)]["t_total"] == 2.0
    assert summary[("bricked", 8)]["speedup_vs_octree"] == pytest.approx(3.0)
    assert summary[("bricked", 8)]["speedup_vs_naive"] == pytest.approx(5.0)
    assert ("bricked", 32) not in summary  # failed runs are reported, not averaged
    best = report.headline(list(summary.values()))
    assert [(h["renderer"], h["brick"]) for h in best] == [("bricked", 8)]
    assert "speedup_vs_octree" in report.table(list(summary.values()))


def test_shading_cost_pairs_each_shaded_run_with_its_flat_one():
    rows = [
        _row("bricked", 1.0, brick=8),
        _row("bricked", 2.5, brick=8, shading=True),
        _row("bricked", 1.0, brick=16, shading=True),  # no flat run at this brick
        _row("octree", 4.0),
        _row("octree", 6.0, shading=True),
    ]
    cost = {(c["renderer"], c["brick"]): c for c in report.shading_cost(report.summarise(rows))}
    assert set(cost) == {("bricked", 8), ("octree", None)}
    assert cost[("bricked", 8)]["shaded_over_flat"] == pytest.approx(2.5)
    assert cost[("octree", None)]["shaded_over_flat"] == pytest.approx(1.5)
    doc = report.document({"omp_threads": 2}, "quick", [], rows, report.summarise(rows))
    assert any(
        line.startswith("shading cost s 8x8x8 2x2 views 64²: bricked (brick 8)")
        and line.endswith("2.50x")
        for line in report.text(doc)
    )


def test_a_tiny_run_writes_consistent_results(tmp_path):
    study = Study(
        "tiny",
        size=20,
        views=((2, 2),),
        totals=(32,),
        bricks=(8, "auto"),
        renderers=("naive", "octree", "bricked", "bricked-paper"),
        steps=2,
    )
    rows = run_studies([study], VolumeSource("supernova"), progress=False, log=lambda m: None)
    assert len(rows) == study.run_count() == 2 * 6  # naive, octree, 2 bricked, 2 bricked-paper
    assert not report.errors(rows)
    for step in (0, 25):
        at = [r for r in rows if r["orbit_step"] == step]
        naive = next(r for r in at if r["renderer"] == "naive")
        octree = next(r for r in at if r["renderer"] == "octree")
        bricked = [r for r in at if r["renderer"] == "bricked"]
        # Skipping only drops transparent samples: octree and leaf-skipping bricks take the same.
        assert octree["samples"] <= naive["samples"]
        assert all(r["samples"] == octree["samples"] for r in bricked)
        assert all(r["t_total"] > 0 and r["samples_per_s"] > 0 for r in at)
        for r in at:  # every renderer has a per-sample cost; the brick pipeline its bandwidths
            assert r["core_ns_per_sample"] > 0 and r["threads"] >= 1
            assert (r["ess_gbs"] is None) == (r["renderer"] == "naive")
            assert (r["transfer_gbs"] is None) == (r["renderer"] not in presets.BRICKED)
            assert (r["composite_gbs"] is None) == (r["renderer"] not in presets.BRICKED)
    summary = report.summarise(rows)
    assert all(s["core_ns_per_sample"] > 0 for s in summary)
    doc = report.document({"cpu": "test", "copy_gbs": 10.0}, "tiny", [study], rows, summary)
    paths = report.write(str(tmp_path), doc)
    doc = json.loads(open(paths["json"]).read())
    assert len(doc["runs"]) == len(rows) and doc["summary"]
    with open(paths["runs"]) as f:
        assert len(list(csv.DictReader(f))) == len(rows)
    text = "\n".join(report.text(doc))
    assert "core_ns_per_sample" in text and "composite_gbs" in text and "memory copy: 10" in text


def test_cli_bench_quick_subset(tmp_path, capsys):
    rc = main(
        [
            "bench",
            "--preset",
            "quick",
            "--studies",
            "headline",
            "--size",
            "24",
            "--no-peer",
            "--no-stream",
            "--no-plots",
            "--out",
            str(tmp_path),
        ]
    )
    assert rc == 0
    out = capsys.readouterr().out
    assert "speedup_vs_octree" in out and "headline" in out and "core-ns/sample" in out
    assert (tmp_path / "results.json").exists() and (tmp_path / "summary.csv").exists()
    machine = json.loads((tmp_path / "results.json").read_text())["machine"]
    assert machine["copy_gbs"] > 0
    assert report.main([str(tmp_path / "results.json")]) == 0  # the tables again, from the file
    assert "core_ns_per_sample" in capsys.readouterr().out


def test_gpu_preset_runs_its_protocol_on_the_cpu(tmp_path):
    """The GPU protocol's code path without a GPU: the same studies, renderers and report,
    at a tiny volume and resolution."""
    lines = []
    result = run_bench(
        "gpu",
        out=str(tmp_path),
        backend="cpu",
        size=16,
        views=(2, 2),
        totals=(32,),
        repeats=1,
        stream=False,
        plots=False,
        progress=False,
        log=lines.append,
    )
    assert not result["failed"] and result["peer"] is None  # the GPU preset has no CPU peer
    gpu = PRESETS["gpu"]
    assert {r["study"] for r in result["rows"]} == {s.name for s in gpu}
    assert {r["renderer"] for r in result["rows"]} == set(RENDERERS)
    assert len(result["rows"]) == sum(len(s.renderer_runs()) for s in gpu)
    assert all(
        s.bricks == (64,) and s.totals == (1024, 4096) and s.views == ((32, 32),) for s in gpu
    )
    samples = {r["samples"] for r in result["rows"] if r["renderer"] != "naive"}
    assert len(samples) == 1  # octree and leaf-skipping bricks take the same samples
    text = "\n".join(lines)
    assert "core_ns_per_sample" in text and "memory copy" in text and "gpu-512" in text


def test_cuda_backend_without_a_device_is_one_clear_line(tmp_path, capsys):
    if cuda.available():
        pytest.skip("a CUDA device works here")
    assert main(["bench", "--preset", "gpu", "--backend", "cuda", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "cuda" in err and "not available" in err
    assert not (tmp_path / "results.json").exists()


def test_bench_overrides_are_checked():
    for kw in (
        dict(views=(2,)),
        dict(views=(0, 2)),
        dict(totals=(32, -1)),
        dict(repeats=0),
        dict(steps=True),
    ):
        with pytest.raises(ValueError, match="must be"):
            run_bench("quick", **kw)


def test_an_interrupted_run_writes_what_it_finished(tmp_path, monkeypatch):
    def one_run_then_interrupted(studies, source, rows, **kw):
        rows.append(_row("octree", 1.0))
        raise KeyboardInterrupt

    monkeypatch.setattr(lfdvr.bench, "run_studies", one_run_then_interrupted)
    with pytest.raises(KeyboardInterrupt):
        run_bench("quick", out=str(tmp_path), plots=False, progress=False, log=lambda m: None)
    doc = json.loads((tmp_path / "results.json").read_text())
    assert doc["machine"]["interrupted"] and len(doc["runs"]) == 1 and doc["summary"]


def test_cli_bench_rejects_unknown_study(capsys):
    assert main(["bench", "--studies", "nope", "--no-peer", "--out", "/tmp/x"]) == 2
    assert "no studies" in capsys.readouterr().err


def test_stream_overlap_measures_both_sources():
    """Both races run to the end (measure raises if the lossless stream loses a step)."""
    from lfdvr.bench.stream_overlap import measure

    m = measure(size=20, steps=3, views=(2, 2), total=32, repeats=1)
    for k in (
        "cpu_sequential_seconds",
        "cpu_pipelined_seconds",
        "wait_sequential_seconds",
        "wait_pipelined_seconds",
        "source_seconds",
        "render_seconds",
    ):
        assert m[k] > 0, k
    # The waiting race sleeps the source's own cost per step, so it cannot beat it.
    assert m["wait_sequential_seconds"] >= m["source_seconds"]


# ------------------------------------------------------------ the profiling drivers
def test_renderer_names_are_the_same_everywhere():
    """profiling/ and the docs name the harness's renderers, and no others."""
    for name in ("cachegrind", "gpu_ncu"):
        choices = next(a.choices for a in _driver(name).parser()._actions if a.dest == "renderers")
        assert list(choices) == list(RENDERERS), name
    docs = (ROOT / "docs" / "benchmarks.md").read_text()
    listed = re.findall(r"^- `([a-z-]+)` —", docs, re.M)
    assert sorted(listed) == sorted(RENDERERS)
    for path in [
        ROOT / "docs" / "benchmarks.md",
        ROOT / "docs" / "cuda.md",
        ROOT / "scripts" / "gpu-check.sh",
        *sorted((ROOT / "profiling").glob("*.py")),
    ]:
        for word in re.findall(r"\bbricked-[a-z]+", path.read_text()):
            assert word in RENDERERS, (path.name, word)


def test_cachegrind_arguments(tmp_path, monkeypatch, capsys):
    cg = _driver("cachegrind")
    args = cg.parser().parse_args([])
    assert (args.views, args.total, args.renderers) == (
        (8, 8),
        (256, 256),
        ["naive", "octree", "bricked"],
    )
    assert cg.parser().parse_args(["--views", "4", "--total", "64x32"]).total == (64, 32)
    for bad in (["--views", "8x"], ["--renderers", "fast"], ["--total", "axb"]):
        with pytest.raises(SystemExit) as e:
            cg.main(bad)
        assert e.value.code == 2
    with pytest.raises(SystemExit):
        cg.main(["--size", "0"])
    monkeypatch.setattr(cg.shutil, "which", lambda name: None)
    assert cg.main(["--out", str(tmp_path)]) == 2
    assert "valgrind not found" in capsys.readouterr().err


def test_cachegrind_child_runs_every_renderer_from_the_handed_volume(tmp_path):
    """What runs under valgrind, here without it: the harness's volume, rig and renderers."""
    cg = _driver("cachegrind")
    volume = save_volume(VolumeSource(size=16).get(), str(tmp_path / "v.npz"))
    samples = {}
    for renderer, stage in [
        (cg.BASELINE, "all"),
        *((r, "all") for r in RENDERERS),
        ("octree", "ess"),
        ("bricked-paper", "ess"),
    ]:
        stats = tmp_path / f"{renderer}-{stage}.json"
        assert (
            cg.main(
                [
                    "--child",
                    renderer,
                    "--stage",
                    stage,
                    "--volume",
                    volume,
                    "--views",
                    "2x2",
                    "--total",
                    "16x16",
                    "--brick-size",
                    "8",
                    "--stats",
                    str(stats),
                ]
            )
            == 0
        )
        samples[renderer, stage] = json.loads(stats.read_text()).get("samples")
    assert samples[cg.BASELINE, "all"] is None and samples["octree", "ess"] is None
    assert samples["octree", "all"] == samples["bricked", "all"] <= samples["naive", "all"]


def test_ncu_arguments(tmp_path, capsys):
    ncu = _driver("gpu_ncu")
    assert ncu.parser().parse_args([]).renderers == list(RENDERERS)
    with pytest.raises(SystemExit):
        ncu.main(["--renderers", "bricked-fast"])
    assert ncu.main(["--ncu", str(tmp_path / "no-ncu")]) == 2
    assert "ncu not found" in capsys.readouterr().err
    assert ncu.main(["--ncu", str(tmp_path / "no-ncu"), "--views", "0"]) == 2
    rows = [
        {
            "renderer": "octree",
            "truncated": False,
            "all": {"launches": 1, "l2_hit_pct": 80.0, "l1_hit_pct": None, "dram_read_bytes": 2e6},
        },
        {"renderer": "naive", "error": "ncu timed out after 1 s"},
    ]
    (tmp_path / "ncu.json").write_text(json.dumps({"args": {}, "rows": rows}))
    assert ncu.main(["--show", str(tmp_path / "ncu.json")]) == 0
    out = capsys.readouterr().out
    assert "80.00" in out and "naive" in out and "timed out" in out


def test_ncu_csv_is_read_in_both_layouts():
    ncu = _driver("gpu_ncu")
    raw = "\n".join(
        [
            "==PROF== Connected to process 123",
            '"ID","Process ID","Process Name","Host Name","Kernel Name","Context","Stream",'
            '"Block Size",'
            '"Grid Size","Device","CC","dram__bytes_read.sum","l1tex__t_sector_hit_rate.pct",'
            '"l1tex__t_sectors.sum","lts__t_sector_hit_rate.pct","lts__t_sectors.sum"',
            '"","","","","","","","","","","","Mbyte","%","sector","%","sector"',
            '"0","1","python3","h","lfdvr_bricked","1","7","(256, 1, 1)","(40, 1, 1)","0","9.0",'
            '"2.5","50","1,000","90","3,000"',
            '"1","1","python3","h","lfdvr_bricked","1","7","(256, 1, 1)","(40, 1, 1)","0","9.0",'
            '"1.5","80","3,000","60","1,000"',
            '"2","1","python3","h","lfdvr_composite","1","7","(16, 16, 1)","(4, 4, 1024)",'
            '"0","9.0",'
            '"0.5","10","1,000","20","1,000"',
        ]
    )
    launches = ncu.parse_ncu_csv(raw)
    assert [r["kernel"] for r in launches] == ["lfdvr_bricked", "lfdvr_bricked", "lfdvr_composite"]
    assert (
        launches[0]["dram__bytes_read.sum"] == 2.5e6 and launches[1]["lts__t_sectors.sum"] == 1000
    )
    agg = ncu.aggregate(launches[:2])
    assert agg["l2_hit_pct"] == pytest.approx((90 * 3000 + 60 * 1000) / 4000)
    assert agg["l1_hit_pct"] == pytest.approx((50 * 1000 + 80 * 3000) / 4000)
    assert agg["dram_read_bytes"] == pytest.approx(4e6) and agg["weighted"]
    details = "\n".join(
        [
            '"ID","Process ID","Process Name","Host Name","Kernel Name","Context","Stream",'
            '"Block Size",'
            '"Grid Size","Device","CC","Section Name","Metric Name","Metric Unit","Metric Value"',
            '"0","1","p","h","lfdvr_naive","1","7","(16, 16, 1)","(8, 8, 1024)","0","9.0",'
            '"Command line profiler '
            'metrics","dram__bytes_read.sum","Gbyte","1.25"',
            '"0","1","p","h","lfdvr_naive","1","7","(16, 16, 1)","(8, 8, 1024)","0","9.0",'
            '"Command line profiler '
            'metrics","lts__t_sector_hit_rate.pct","%","71.5"',
        ]
    )
    (rec,) = ncu.parse_ncu_csv(details)
    assert rec == {
        "kernel": "lfdvr_naive",
        "dram__bytes_read.sum": 1.25e9,
        "lts__t_sector_hit_rate.pct": 71.5,
    }
    assert ncu.aggregate([rec])["l2_hit_pct"] == 71.5 and not ncu.aggregate([rec])["weighted"]
