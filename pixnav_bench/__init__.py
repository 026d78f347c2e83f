"""pixnav_bench: rollout evaluation (SR, SPL, Soft SPL, DTG), offline validation,
noise and history sweeps, latency, the results store and the leaderboard."""
