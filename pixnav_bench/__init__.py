"""pixnav_bench: rollout evaluation (SR, SPL, Soft SPL, DTG), offline validation,
noise and history sweeps, latency, the results store and the leaderboard.

``pixnav_bench.evaluate(agent, benchmark, **settings)`` runs any agent (a built-in, a
registry model, or a user's ``package.module:factory``) and returns the result dictionary
``pixnav-bench eval`` saves; ``pixnav_bench.env`` holds the Gymnasium environment
``PixNav-v0``, registered on import of this package."""

__all__ = ["evaluate"]


def __getattr__(name: str):
    # lazy, so that `pixnav-bench --help` and the Gymnasium registration stay light
    if name == "evaluate":
        from .evaluation import evaluate

        return evaluate
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _register_env() -> None:
    """Register PixNav-v0 with Gymnasium when it is installed (an entry point, no import of the env)."""
    try:
        from gymnasium.envs.registration import register, registry
    except ImportError:  # gymnasium is a dependency; a bare checkout without it still imports
        return
    if "PixNav-v0" not in registry:
        register(id="PixNav-v0", entry_point="pixnav_bench.env:PixNavEnv")


_register_env()
