"""MOSDB tasks: the registry and the environments behind it."""

from mosdb.envs.observation import actor_observations
from mosdb.envs.registry import (
    TASKS,
    TaskSpec,
    TaskUnavailableError,
    UnknownTaskError,
    get_task,
    task_names,
)


def make_env(task: str | TaskSpec, physics: str = "mujoco-2.3"):
    """Build one task as a PettingZoo ``ParallelEnv`` (``VelocityEnv`` or ``GoalEnv``, by suite);
    unavailable tasks raise with the reason. ``physics`` applies to velocity tasks (see
    ``mosdb.envs.velocity.PHYSICS``)."""
    spec = task if isinstance(task, TaskSpec) else get_task(task)
    if not spec.available:
        raise TaskUnavailableError(f"task {spec.name!r} is unavailable: {spec.reason}")
    if spec.suite == "goal":
        from mosdb.envs.goal.env import GoalEnv

        return GoalEnv(spec)
    from mosdb.envs.velocity import VelocityEnv

    return VelocityEnv(spec, physics=physics)


def make_vector_env(task: str, num_envs: int, seed: int = 0, local_observations: bool = True,
                    physics: str = "mujoco-2.3"):
    """Build N in-process copies of a task with auto-reset (see :class:`VectorVelocityEnv`; any suite)."""
    spec = get_task(task)
    if not spec.available:
        raise TaskUnavailableError(f"task {spec.name!r} is unavailable: {spec.reason}")
    from mosdb.envs.vector import VectorVelocityEnv

    return VectorVelocityEnv(spec, num_envs, seed=seed, local_observations=local_observations, physics=physics)


__all__ = ["TASKS", "TaskSpec", "TaskUnavailableError", "UnknownTaskError", "actor_observations", "get_task",
           "make_env", "make_vector_env", "task_names"]
