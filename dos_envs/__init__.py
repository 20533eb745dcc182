"""DOS: Driving in Occlusion Simulation, the ReasonNet paper's occlusion benchmark on highway-env.

Importing this package registers the four scenario IDs with Gymnasium. `gym.make("dos_envs:dos/ParkedCars-v0")`
imports it on demand.
"""
from gymnasium.envs.registration import register, registry

# scenario name -> (Gymnasium ID, paper number, entry point)
SCENARIOS: dict[str, tuple[str, int, str]] = {
    "parked_cars": ("dos/ParkedCars-v0", 1, "dos_envs.envs.parked_cars:ParkedCarsEnv"),
    "sudden_brake": ("dos/SuddenBrake-v0", 2, "dos_envs.envs.sudden_brake:SuddenBrakeEnv"),
    "left_turn": ("dos/LeftTurn-v0", 3, "dos_envs.envs.left_turn:LeftTurnEnv"),
    "red_light_runner": ("dos/RedLightRunner-v0", 4, "dos_envs.envs.red_light_runner:RedLightRunnerEnv"),
}
ENV_IDS: list[str] = [env_id for env_id, _, _ in SCENARIOS.values()]
from dos_envs.contract import EVAL_CASES, NUM_CASES, TRAIN_CASES  # noqa: F401  (re-exported)

for _env_id, _, _entry in SCENARIOS.values():
    if _env_id not in registry:
        register(id=_env_id, entry_point=_entry)
