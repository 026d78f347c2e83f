"""``pixnav-bench``: rollout evaluation and sweeps, benchmark files, offline
validation, latency, the model table, episode figures and the leaderboard.

    pixnav-bench eval --model NAME [--checkpoint PATH | --preset paper|cpu-small] ...
    pixnav-bench make-benchmark --scenes SPEC ... --episodes N --seed S --out FILE
    pixnav-bench validate --model NAME --checkpoint PATH --data DIR [--split val]
    pixnav-bench latency --model NAME [--checkpoint PATH | --preset P] [--history 64] [--device cpu|cuda]
    pixnav-bench models [--json]
    pixnav-bench show RESULT --episode I [--out FILE.png] [--video FILE.mp4|.gif] | --all-failures DIR
    pixnav-bench compare RESULT_A RESULT_B [--json]
    pixnav-bench report RESULTS... --out DIR

The parser is ``pixnav_bench/cli_parser.py``; this module holds the subcommands and ``main``.
The toolkit's one command-line convention (``pixnav_core/cli_run.py``): exit 0 success, 1 a
failure (the toolkit's error or an OSError: one line on stderr), 2 a usage error or an
impossible setting (``BenchConfigError``), 130 Ctrl-C, 143 SIGTERM (``eval`` keeps its finished
batches: ``--resume`` continues it, ``pixnav_bench/batch_store.py``). Results (tables, reports, ``--json``)
on stdout; progress, notes of the files written and warnings on stderr.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from pixnav_core.cli_run import print_json, run_subcommands
from pixnav_core.outputs import check_output

from .cli_parser import PROG, build_parser
from .errors import BenchConfigError
from .metrics import TABLE_GROUPS


def _check_device(device: str) -> None:
    """BenchConfigError for --device cuda on a machine where torch sees no CUDA device."""
    if device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise BenchConfigError("--device", "cuda asked for, but torch sees no CUDA device")


# ---------------------------------------------------------------------------
# eval


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _benchmark_for(args):
    """The benchmark of an eval: a file (subset with --episodes) or episodes sampled from --scenes."""
    from pixnav_data.sim.config import SimConfig
    from pixnav_data.sim.scenes import resolve_scenes

    from .episode_sets import DEFAULT_BENCHMARK, load_benchmark, make_benchmark
    from .results import self_hash

    if args.scenes:
        refs = resolve_scenes(args.scenes, up=args.up or "y", allow_untextured=args.allow_untextured,
                              root=args.scenes_root)
        n = args.episodes or 90
        bench = make_benchmark(refs, SimConfig(), n, args.seed, bench_id="sampled", specs=args.scenes,
                               progress=True)
        bench.id = f"sampled-{self_hash(bench.to_doc())[:12]}"
        bench.sha256 = self_hash(bench.to_doc())
        return bench
    bench = load_benchmark(args.benchmark or DEFAULT_BENCHMARK)
    if args.up is not None:
        differ = [s["id"] for s in bench.scenes if s["kind"] == "file" and s["up"] != args.up]
        if differ:
            raise BenchConfigError("--up", f"{bench.source} records up {'z' if args.up == 'y' else 'y'} for "
                                           f"{differ[0]}; a benchmark file fixes its scenes' up axis")
    return bench.subset(args.episodes)


def _items(args, spec, base):
    """(spec, settings) pairs of the run or sweep, and the swept setting (None for one run)."""
    from dataclasses import replace

    noise, hist = args.noise_std, args.history
    if len(noise) > 1 and hist and len(hist) > 1:
        raise BenchConfigError("--noise-std/--history", "give a list to one of them at a time")
    if hist and not spec.registry:
        raise BenchConfigError("--history", f"agent {spec.name!r} is not a registry model: it has no history")
    if any(v > 0 for v in noise) and spec.builtin:
        raise BenchConfigError("--noise-std", f"built-in agent {spec.name!r} sees no observations")
    hist = hist or [None]
    items = [(replace(spec, history=k), replace(base, noise_std=s)) for s in noise for k in hist]
    sweep = "noise_std" if len(noise) > 1 else "history" if len(hist) > 1 else None
    return items, sweep


def _ci(g: dict, key: str) -> str:
    v = g[key]
    if v["mean"] is None:
        return "-"
    return f"{v['mean']:.3f} [{v['ci95'][0]:.3f}, {v['ci95'][1]:.3f}]"


def format_run(model: str, bench, metrics: dict, settings: dict, path: Path, twins: dict | None = None) -> str:
    """The per-difficulty and overall table of one run (and its twin metrics, when it has them)."""
    head = (f"{'group':8s} {'n':>4s}  {'SR [95% CI]':22s} {'SPL [95% CI]':22s} {'SoftSPL':>7s} {'DTG m':>6s} "
            f"{'stop':>5s} {'steps':>5s} {'policy ms/step mean':>19s} {'p95':>6s}")
    k = f", k = {settings['k']}" if "k" in settings else ""
    control = settings.get("goal_control", "none")
    lines = [f"{model}{k} on {bench.id} (sha256 {bench.sha256[:12]}), seed {settings['seed']}, "
             f"max steps {settings['max_steps']}, noise std {settings['noise_std']:g}"
             + (f", goal control {control}" if control != "none" else "")
             + (", stop required" if settings["require_stop"] else "")
             + (", PixNav's success rule" if settings.get("success_rule") == "pixnav" else ""), head]
    for grp in TABLE_GROUPS:
        g = metrics[grp]
        if g["episodes"] == 0:
            lines.append(f"{grp:8s} {0:4d}  (no episodes)")
            continue
        dtg = "-" if g["dtg"]["mean"] is None else f"{g['dtg']['mean']:.2f}"
        st = g["step_time_s"]
        lines.append(f"{grp:8s} {g['episodes']:4d}  {_ci(g, 'sr'):22s} {_ci(g, 'spl'):22s} "
                     f"{g['soft_spl']['mean']:7.3f} {dtg:>6s} {g['stop_rate']:5.2f} {g['steps_mean']:5.1f} "
                     f"{1000 * st['mean']:19.3f} {1000 * st['p95']:6.3f}")
    if twins is not None:
        lines += ["", f"twin goals: {'group':8s} {'pairs':>5s}  {'mask-following [95% CI]':26s} "
                      f"{'cross-success [95% CI]':26s} {'SR':>6s} {'twin SR':>7s}"]
        for grp in TABLE_GROUPS:
            g = twins["metrics"][grp]
            if g["pairs"] == 0:
                lines.append(f"            {grp:8s} {0:5d}  (no pairs)")
                continue
            lines.append(f"            {grp:8s} {g['pairs']:5d}  {_ci(g, 'mask_following'):26s} "
                         f"{_ci(g, 'cross_success'):26s} {g['sr']:6.3f} {g['twin_sr']:7.3f}")
    unshuffled = settings.get("goal_control_unshuffled")
    if unshuffled:
        lines.append(f"same-scene-shuffle: {len(unshuffled)} episode(s) kept their own goal (the only one of "
                     f"their scene): {', '.join(unshuffled[:8])}{' ...' if len(unshuffled) > 8 else ''}")
    lines.append(f"result: {path}")
    return "\n".join(lines) + "\n"


def format_sweep(model: str, sweep: str, rows: list[tuple[object, dict]]) -> str:
    """Tables 5 (noise std) and 6 (K) of the paper: SR and SPL per difficulty for each value."""
    label = "Standard Deviation" if sweep == "noise_std" else "K"
    title = ("Table 5: robustness to Gaussian observation noise of mean zero" if sweep == "noise_std"
             else "Table 6: sensitivity to K, the number of history frames")
    head = f"{'Model':28s} {label:>18s}" + "".join(f" {d + ' SR':>10s} {d + ' SPL':>11s}"
                                                    for d in (g.capitalize() for g in TABLE_GROUPS))
    lines = [title, head]
    for i, (value, m) in enumerate(rows):
        cells = ""
        for grp in TABLE_GROUPS:
            g = m[grp]
            sr = "-" if g["sr"]["mean"] is None else f"{g['sr']['mean']:.4f}"
            spl = "-" if g["spl"]["mean"] is None else f"{g['spl']['mean']:.4f}"
            cells += f" {sr:>10s} {spl:>11s}"
        lines.append(f"{model if i == 0 else '':28s} {value:>18}{cells}")
    return "\n".join(lines) + "\n"


def cmd_eval(args) -> int:
    from .agents import AgentSpec, build_model, check_spec
    from .batch_store import BatchStore
    from .evaluation import run_results
    from .results import write_result
    from .rollout import RolloutSettings, run_many
    from .show import write_trajectories

    _check_device(args.device)
    check_output(args.out, folder=True)
    control = args.goal_control or "none"
    if args.shuffle_goals:
        if control not in ("none", "cross-scene-shuffle"):
            raise BenchConfigError("--shuffle-goals", f"is --goal-control cross-scene-shuffle; it conflicts with "
                                                      f"--goal-control {control}")
        control = "cross-scene-shuffle"
    from .plugins import check_agent_path, parse_agent_args

    if args.agent is not None:
        check_agent_path(args.agent)
    elif args.agent_arg:
        raise BenchConfigError("--agent-arg", "goes with --agent package.module:factory, not --model")
    name = args.agent if args.agent is not None else args.model
    spec = AgentSpec(name, checkpoint=args.checkpoint, preset=args.preset, k=args.k,
                     weights_seed=args.seed, device=args.device, agent_args=parse_agent_args(args.agent_arg),
                     protocol=args.protocol)
    base = RolloutSettings(max_steps=args.max_steps, batch_size=args.batch_size, seed=args.seed,
                           goal_control=control, require_stop=args.require_stop, success_rule=args.success_rule,
                           save_trajectories=args.save_trajectories, run_twins=not args.no_twins)
    items, sweep = _items(args, spec, base)
    # a wrong name or model file fails here, before any progress is printed (not in a worker, later)
    check_spec(spec, args.max_steps)
    if spec.checkpoint is not None:
        build_model(spec)
    bench = _benchmark_for(args)
    _say(f"{name}: {len(bench.episodes)} episodes of {bench.id}, {len(items)} run(s), "
         f"{args.workers} worker(s)")
    outputs = []
    with BatchStore(args.out, bench, items, resume=args.resume, command=f"{PROG} eval") as store:
        runs = run_many(bench, items, scenes_root=args.scenes_root, allow_untextured=args.allow_untextured,
                        workers=args.workers, executor=args.executor, threads=args.threads, progress=True,
                        store=store)
        for run, result in zip(runs, run_results(runs, bench, workers=args.workers, executor=args.executor,
                                                 scenes_root=args.scenes_root)):
            path = write_result(args.out, result)
            doc = json.loads(path.read_text(encoding="utf-8"))
            if args.save_trajectories:
                try:
                    tp = write_trajectories(path, doc, bench, run.trajectories)
                except BaseException:  # a full disk: a result without the trajectories asked for is not left
                    path.unlink(missing_ok=True)
                    raise
                _say(f"wrote {tp}")
            outputs.append((run, doc, path))
        store.finish()
    if sweep is None:
        run, doc, path = outputs[0]
        if args.json:
            print_json({"model": name, "benchmark_id": bench.id, "benchmark_sha256": bench.sha256,
                        "run_id": doc["run_id"], "result_file": str(path), "settings": doc["settings"],
                        "parameters": doc["parameters"], **doc["metrics"],
                        "twins": None if doc["twins"] is None else doc["twins"]["metrics"]})
        else:
            sys.stdout.write(format_run(name, bench, doc["metrics"], doc["settings"], path, doc["twins"]))
        return 0
    rows = [(doc["settings"][sweep], doc["metrics"]) for _, doc, _ in outputs]
    if args.json:
        print_json({"model": name, "benchmark_id": bench.id, "sweep": sweep,
                    "runs": [{"value": v, "run_id": doc["run_id"], "result_file": str(path), **doc["metrics"]}
                             for (v, _), (_, doc, path) in zip(rows, outputs)]})
    else:
        sys.stdout.write(format_sweep(name, sweep, rows))
        for _, _, path in outputs:
            sys.stdout.write(f"result: {path}\n")
    return 0


# ---------------------------------------------------------------------------
# the other commands


def cmd_make_benchmark(args) -> int:
    from pixnav_data.sim.config import SimConfig
    from pixnav_data.sim.scenes import resolve_scenes

    from .episode_sets import make_benchmark, write_benchmark
    from .pixnav_sampler import make_pixnav_benchmark

    out = check_output(args.out, folder=False)
    refs = resolve_scenes(args.scenes, up=args.up or "y", allow_untextured=args.allow_untextured,
                          root=args.scenes_root)
    common = dict(bench_id=args.id or out.stem, version=args.version, notes=args.notes, specs=args.scenes,
                  progress=True, difficulties=args.difficulties, twins=args.twins)
    if args.sampler == "pixnav":  # PixNav's own rule draws from the full view by definition
        bench = make_pixnav_benchmark(refs, SimConfig(), args.episodes, args.seed, **common)
    else:
        bench = make_benchmark(refs, SimConfig(), args.episodes, args.seed, **common, stream=args.sampler_stream)
    path = write_benchmark(out, bench)
    counts = bench.sampler["difficulties"]
    _say(f"wrote {path}: {len(bench.episodes)} episodes ({', '.join(f'{d} {n}' for d, n in counts.items())}) "
         f"over {len(refs)} scene(s), sha256 {bench.sha256[:12]}")
    if bench.notes:
        _say(f"notes: {bench.notes}")
    return 0


def cmd_validate(args) -> int:
    from .validate import format_table1, load_for_validation, validate_model

    _check_device(args.device)
    model = load_for_validation(args.model, args.checkpoint, args.device)
    res = validate_model(model, args.data, args.split, batch_size=args.batch_size, num_workers=args.loader_workers,
                         device=args.device)
    if args.json:
        print_json({"model": args.model, "checkpoint": args.checkpoint, "split": args.split, **res})
    else:
        sys.stdout.write(format_table1(args.model, res))
    return 0


def cmd_latency(args) -> int:
    from .agents import AgentSpec, check_spec
    from .episode_sets import DEFAULT_BENCHMARK, load_benchmark
    from .latency import format_latency, measure_latency
    from .results import new_result, write_result
    from .rollout import result_settings

    _check_device(args.device)
    check_output(args.out, folder=True)
    spec = AgentSpec(args.model, checkpoint=args.checkpoint, preset=args.preset, history=args.history,
                     weights_seed=args.seed, device=args.device)
    check_spec(spec, args.steps)
    bench = load_benchmark(args.benchmark or DEFAULT_BENCHMARK)
    lat, run = measure_latency(bench, spec, steps=args.steps, episodes=args.episodes, scenes_root=args.scenes_root,
                               threads=args.threads, runtime=args.runtime)
    sub = bench.subset(args.episodes)
    settings = {**result_settings(run, sub, workers=1, executor="local", scenes_root=args.scenes_root),
                "latency": lat}
    step_latency = {"mean_s": lat["streaming"]["mean_s"], "p95_s": lat["streaming"]["p95_s"],
                    "median_s": lat["streaming"]["median_s"], "device": args.device, "source": "latency",
                    "non_streaming_mean_s": lat["non_streaming"]["mean_s"],
                    "baseline_mean_s": lat["baseline"]["mean_s"], "speed_up": lat["speed_up"]["streaming"]}
    result = new_result(args.model, f"latency:{sub.id}", bench.sha256, settings, run.records,
                        checkpoint=args.checkpoint, parameters=run.parameters, step_latency=step_latency)
    path = write_result(args.out, result)
    if args.json:
        print_json({"model": args.model, "result_file": str(path), **lat})
    else:
        sys.stdout.write(format_latency(args.model, lat) + f"result: {path}\n")
    return 0


def model_table() -> list[dict]:
    """Every registry model with its measured parameter count (paper preset) beside the paper's."""
    import torch

    import pixnav_models
    from pixnav_models.registry import MODELS

    rows = []
    for name in pixnav_models.names():
        with torch.device("meta"):  # counts without allocating 50 M parameters per model
            model = pixnav_models.build(name, preset="paper")
        n = int(sum(p.numel() for p in model.parameters()))
        v = MODELS[name]
        rows.append({"name": name, "title": v.title, "parameters": n, "paper_parameters": v.paper_params,
                     "difference": n - v.paper_params, "modalities": list(model.config.modalities),
                     "presets": pixnav_models.registry.presets(name)})
    return rows


def cmd_models(args) -> int:
    rows = model_table()
    if args.json:
        print_json(rows)
        return 0
    print(f"{'name':32s} {'params (paper preset)':>22s} {'paper':>12s} {'diff':>10s}  modalities  title")
    for r in rows:
        print(f"{r['name']:32s} {r['parameters']:22,d} {r['paper_parameters']:12,d} {r['difference']:+10,d}  "
              f"{'+'.join(r['modalities']):10s}  {r['title']}")
    return 0


def cmd_show(args) -> int:
    from .show import show_episode, video_episode, video_failures

    if args.out is None and args.video is None and args.all_failures is None:
        raise BenchConfigError("show", "give --out FILE.png, --video FILE.mp4|.gif or --all-failures DIR")
    if (args.out is not None or args.video is not None) and args.episode is None:
        raise BenchConfigError("--episode", "--out and --video draw one episode: give --episode I or ID")
    if args.gif and args.all_failures is None:
        raise BenchConfigError("--gif", "goes with --all-failures (for one video, name it FILE.gif)")
    for path, folder in ((args.out, False), (args.video, False), (args.all_failures, True)):
        if path is not None:
            check_output(path, folder=folder, parents=folder)
    if args.out is not None:
        path = show_episode(args.result, args.episode, args.out, scenes_root=args.scenes_root,
                            max_frames=args.max_frames)
        _say(f"wrote {path}")
    if args.video is not None:
        path, n, (w, h) = video_episode(args.result, args.episode, args.video, scenes_root=args.scenes_root,
                                        fps=args.fps, scale=args.scale)
        _say(f"wrote {path}: {n} frames (the start and {n - 1} steps), {w}x{h}, {args.fps} fps")
    if args.all_failures is not None:
        paths = video_failures(args.result, args.all_failures, suffix=".gif" if args.gif else ".mp4",
                               scenes_root=args.scenes_root, fps=args.fps, scale=args.scale)
        _say(f"wrote {len(paths)} video(s) of failed episodes to {args.all_failures}")
    return 0


def cmd_compare(args) -> int:
    from .compare import compare_results, format_comparison

    c = compare_results(args.a, args.b)
    if args.json:
        print_json(c)
    else:
        print(format_comparison(c), end="")
    return 0


def cmd_leaderboard(args) -> int:
    from .leaderboard import WIDE_COLUMNS, parse_columns, run_leaderboard

    if args.plot is not None:
        check_output(args.plot, folder=False)
    columns = WIDE_COLUMNS if args.wide else None if args.columns is None else parse_columns(args.columns)
    return run_leaderboard(args.results, benchmark=args.benchmark, fmt=args.format, plot=args.plot,
                           reported=args.reported, columns=columns, sweeps=not args.no_sweeps,
                           controls=not args.no_controls)


def cmd_report(args) -> int:
    from .report import write_report

    check_output(args.out, folder=True)
    index = write_report(args.results, args.out, reported=not args.no_reported, gallery=args.gallery,
                         scenes_root=args.scenes_root)
    _say(f"wrote {index} (open it in a browser)")
    return 0


def cmd_export(args) -> int:
    from .episode_sets import load_benchmark
    from .habitat import export_benchmark

    check_output(args.out, folder=False)
    bench = load_benchmark(args.benchmark)
    path = export_benchmark(bench, args.out)
    print(f"{len(bench.episodes)} episodes of {bench.id} -> {path}", file=sys.stderr)
    return 0


def cmd_import(args) -> int:
    from .habitat import import_benchmark

    check_output(args.out, folder=False)
    bench = import_benchmark(args.file, args.out)
    print(f"{len(bench.episodes)} episodes -> {bench.path} (sha256 {bench.sha256[:12]})", file=sys.stderr)
    return 0


COMMANDS = {"eval": cmd_eval, "make-benchmark": cmd_make_benchmark, "validate": cmd_validate,
            "latency": cmd_latency, "models": cmd_models, "show": cmd_show, "compare": cmd_compare,
            "leaderboard": cmd_leaderboard, "report": cmd_report, "export": cmd_export, "import": cmd_import}


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``pixnav-bench``; returns the exit status (``pixnav_core/cli_run.py``)."""
    return run_subcommands(PROG, build_parser, COMMANDS, argv,
                           {"eval": "interrupted; finished batches are kept (rerun with --resume)"})


if __name__ == "__main__":
    sys.exit(main())
