"""``pixnav_bench.evaluate``: the benchmark from Python, one call per run.

    >>> import pixnav_bench
    >>> result = pixnav_bench.evaluate("my_policies:make_policy", "procedural-val-v2-90", episodes=8,
    ...                                agent_args={"speed": 2})
    >>> result["metrics"]["overall"]["spl"]["mean"]

``agent`` is what ``pixnav-bench eval`` takes: a built-in agent (``oracle``, ``random``, ...),
a registry model (with ``checkpoint=`` or ``preset=``), a user's policy as an import path
``package.module:factory`` (``pixnav_bench.plugins``), or the factory itself (a module-level
function or class). The return value is the result dictionary the command line saves, self-hash
included; ``out=DIR`` writes it there too.
"""

from __future__ import annotations


from .agents import AgentSpec
from .errors import BenchConfigError
from .plugins import is_agent_path, parse_agent_args, path_of
from .rollout_settings import RolloutSettings


def agent_spec(agent, *, checkpoint=None, preset=None, k=None, seed: int = 0, device: str = "cpu",
               agent_args: dict | None = None, protocol: str = "toolkit") -> AgentSpec:
    """The AgentSpec of an agent name, import path or factory; ``agent_args`` its factory's keywords."""
    name = agent if isinstance(agent, str) else path_of(agent) if callable(agent) else None
    if name is None:
        raise BenchConfigError("agent", f"must be a name, an import path package.module:factory or a factory, "
                                        f"got {type(agent).__name__}")
    args = parse_agent_args([f"{key}={_json(v)}" for key, v in (agent_args or {}).items()])
    if args and not is_agent_path(name):
        raise BenchConfigError("agent_args", f"only a package.module:factory agent takes arguments, not {name!r}")
    return AgentSpec(name, checkpoint=None if checkpoint is None else str(checkpoint), preset=preset, k=k,
                     weights_seed=seed, device=device, agent_args=args, protocol=protocol)


def _json(v) -> str:
    import json

    return json.dumps(v)


def run_results(runs, bench, *, workers: int, executor: str, scenes_root=None) -> list[dict]:
    """The result dictionary of each run (as ``write_result`` saves it: self-hash included)."""
    from .results import new_result, self_hash
    from .rollout import result_settings

    out = []
    for run in runs:
        settings = result_settings(run, bench, workers=workers, executor=executor, scenes_root=scenes_root)
        result = new_result(run.spec.name, bench.id, bench.sha256, settings, run.records,
                            checkpoint=run.spec.checkpoint, parameters=run.parameters,
                            twin_episodes=run.twin_records, cross=run.cross)
        result["sha256"] = self_hash(result)
        out.append(result)
    return out


def evaluate(agent, benchmark=None, *, scenes_root=None, episodes: int | None = None,
             seed: int = RolloutSettings.seed, max_steps: int = RolloutSettings.max_steps,
             batch_size: int = RolloutSettings.batch_size, require_stop: bool = RolloutSettings.require_stop,
             goal_control: str = "none", run_twins: bool = RolloutSettings.run_twins,
             noise_std: float = RolloutSettings.noise_std, history: int | None = None, checkpoint=None,
             preset: str | None = None, k: int | None = None, device: str = "cpu", agent_args: dict | None = None,
             protocol: str = "toolkit", success_rule: str = "toolkit", workers: int = 1, executor: str = "local", threads: int | None = None,
             allow_untextured: bool = False, out=None, progress: bool = False) -> dict:
    """Roll ``agent`` out on ``benchmark`` (an id of a shipped benchmark, a benchmark file or a loaded
    ``Benchmark``; default the shipped default) and return the result dictionary ``pixnav-bench eval``
    saves. The settings are ``pixnav-bench eval``'s options by the same names (``episodes``: the
    benchmark's first N). ``out``: also write the result into that folder."""
    from dataclasses import replace

    from .episode_sets import DEFAULT_BENCHMARK, Benchmark, load_benchmark
    from .results import write_result
    from .rollout import run_many

    spec = agent_spec(agent, checkpoint=checkpoint, preset=preset, k=k, seed=seed, device=device,
                      agent_args=agent_args, protocol=protocol)
    if history is not None:
        spec = replace(spec, history=history)
    bench = benchmark if isinstance(benchmark, Benchmark) else load_benchmark(benchmark or DEFAULT_BENCHMARK)
    bench = bench.subset(episodes)
    st = RolloutSettings(max_steps=max_steps, batch_size=batch_size, seed=seed, noise_std=noise_std,
                         goal_control=goal_control, require_stop=require_stop, run_twins=run_twins,
                         success_rule=success_rule)
    runs = run_many(bench, [(spec, st)], scenes_root=scenes_root, allow_untextured=allow_untextured,
                    workers=workers, executor=executor, threads=threads, progress=progress)
    result = run_results(runs, bench, workers=workers, executor=executor,
                         scenes_root=scenes_root)[0]
    if out is not None:
        write_result(out, result)
    return result
