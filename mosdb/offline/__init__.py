"""Offline training shared by baselines/ and mosdt/: policy protocol, training loop, evaluation, params.

Importing this package does not import torch (the loop imports it when it runs).
"""

from mosdb.offline.evaluation import EvalResult, evaluate
from mosdb.offline.loop import (
    NaNLossError,
    RunResult,
    config_from_dict,
    latest_checkpoint,
    load_algorithm,
    load_checkpoint,
    train,
)
from mosdb.offline.params import algorithm_names, count_params, register_params
from mosdb.offline.policy import VIEWS, Algorithm, Policy

__all__ = ["VIEWS", "Algorithm", "EvalResult", "NaNLossError", "Policy", "RunResult", "algorithm_names",
           "config_from_dict", "count_params", "evaluate", "latest_checkpoint", "load_algorithm",
           "load_checkpoint", "register_params", "train"]
