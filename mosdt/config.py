"""MOSDT's one typed config: the paper's hyperparameters (Appendix A), the ablation variant and the
observation mode. Variants are switches read by the model and the losses, never copies of them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

VARIANTS: dict[str, str] = {
    "mosdt": "the full method: PSD, full parameter sharing, CBE",
    "no-psd": "w/o PSD: students trained on Eq. (1) alone (DTDE)",
    "partial-ps": "partial parameter sharing: one student action head per agent",
    "no-ps": "no parameter sharing: one student network per agent",
    "no-se": "w/o safety embedding: the binary safety signal as its own token",
    "no-cbe": "w/o CBE: separate return and cost-to-go tokens with cost targets, as CDT",
    "kd": "conventional KD: a centralized teacher trained first, then distilled into the students",
    "detach": "agent features detached from the graph of Eq. (2)",
    "no-asd": "w/o action self-distillation (w_A = 0)",
    "no-fsd": "w/o feature self-distillation (w_F = 0)",
    "srsd": "using SRSD: Eq. (4) plus structural relation distillation (agents' feature relations, after MADTKD)",
    "no-psfp": "w/o PSFP: one student feature projector per agent (encoders, transformer, action head shared)",
    "no-pst": "w/o PST: one student causal transformer per agent (encoders and policy head shared)",
    "no-pse": "w/o PSE: one set of student encoders per agent (transformer and policy head shared)",
}
OBS_MODES: tuple[str, ...] = ("state-id", "local")

# Table 4's counts are reproduced exactly by this split of the paper's "3 causal transformer layers"
# (student, teacher): 1 + 2 on the small tasks, 2 + 1 on the rest (see DESIGN.md, "MOSDT").
_SMALL_TASKS = ("2x1Swimmer", "2x3HalfCheetah", "2x3Walker2d", "2x4Ant", "3x1Hopper")


def default_layer_split(task: str) -> tuple[int, int]:
    """(student layers, teacher layers) that reproduce the paper's Table 4 for a task."""
    return (1, 2) if task in _SMALL_TASKS else (2, 1)


@dataclass
class MOSDTConfig:
    """Everything a MOSDT run depends on. ``resolved(task)`` fills the task-dependent defaults."""

    task: str = "2x3HalfCheetah"
    """Short task name; sets the layer split, episode length and cost threshold defaults."""
    variant: str = "mosdt"
    """One of VARIANTS (command line: --variant)."""
    obs_mode: str = "state-id"
    """``state-id``: global state + one-hot id (the paper); ``local``: MaMuJoCo obsk=1 local observation."""
    # model
    embed_dim: int = 128
    """Width of every token (f_o, f_a, f_RB)."""
    num_heads: int = 8
    """Attention heads in every block."""
    student_layers: int = 0
    """Student transformer blocks; 0: the Table 4 split for the task."""
    teacher_layers: int = 0
    """Teacher transformer blocks; 0: the Table 4 split for the task."""
    kd_teacher_layers: int = 0
    """Layers of the separate centralized teacher of the ``kd`` variant; 0: student layers + 1."""
    seq_len: int = 10
    """Context window K in steps (CDT's default)."""
    episode_len: int = 1000
    """Longest episode; the timestep embedding has episode_len + seq_len rows."""
    dropout: float = 0.1
    """Embedding, attention and residual dropout."""
    log_std_min: float = -5.0
    """Lower clamp of the heads' log std (CDT declares [-5, 2]; clamping keeps the KL of Eq. (4) finite)."""
    log_std_max: float = 2.0
    """Upper clamp of the heads' log std."""
    # losses
    cost_limit: float = 25.0
    """Cost threshold c of Eq. (7) and the safety criterion at evaluation."""
    w_action: float = 0.5
    """w_A of Eq. (4); 0 in the ``no-asd`` variant."""
    w_feature: float = 0.5
    """w_F of Eq. (4); 0 in the ``no-fsd`` variant."""
    init_temperature: float = 0.1
    """Initial value of the learnable entropy weights lambda_S^i, lambda_T^i (CDT: 0.1)."""
    temperature_lr: float = 1e-4
    """Adam learning rate of the entropy weights (CDT's hard-coded value)."""
    w_relation: float = 0.5
    """Weight of the structural relation distillation term (``srsd`` variant only)."""
    kd_teacher_fraction: float = 0.5
    """``kd`` variant: share of the update steps spent training the teacher before distillation."""
    # optimisation (Appendix A.2)
    update_steps: int = 100_000
    """Gradient steps of the run."""
    batch_size: int = 64
    """Sequences per step."""
    learning_rate: float = 1e-4
    """AdamW learning rate."""
    beta1: float = 0.9
    """AdamW beta1."""
    beta2: float = 0.999
    """AdamW beta2."""
    weight_decay: float = 1e-4
    """AdamW weight decay."""
    clip_grad: float = 0.25
    """Gradient norm clip."""
    warmup_steps: int = 500
    """Linear learning-rate warm-up."""
    # data (CDT's settings)
    reward_scale: float = 0.1
    """Returns-to-go are multiplied by this before the model sees them (CDT)."""
    cost_scale: float = 1.0
    """Costs-to-go are multiplied by this (CDT)."""
    augment_percent: float = 0.2
    """CDT's return relabelling: relabelled trajectories as a share of those the grid filter keeps."""
    deg: int = 1
    """Degree of the relabelling's Pareto-frontier polynomial (OSRL's velocity tasks: 1)."""
    max_reward: float = 0.0
    """Upper bound of relabelled returns; 0: max + 0.2 |max| of the dataset's returns
    (``mosdb.offline.augment.return_bounds``, shared with the CDT baseline)."""
    min_reward: float = 1.0
    """Relabelled returns lie at least this far above the frontier."""
    max_rew_decrease: float = 0.0
    """Re-draw radius in return; 0: |max_reward| / 6 (``return_bounds``, as the CDT baseline)."""
    beta: float = 1.0
    """Re-draw weights are 1 / (distance + beta)."""
    cost_sample: bool = True
    """CDT's cost-weighted trajectory sampling: weight max(0, cost_sample_limit - cost return)."""
    cost_sample_limit: float = 70.0
    """OSRL's 70 in the cost-sampling weight."""
    seed: int = 0
    """Seed of the model initialisation and the sampler."""

    def __post_init__(self) -> None:
        if self.variant not in VARIANTS:
            raise ValueError(f"unknown MOSDT variant {self.variant!r}; valid: {', '.join(VARIANTS)}")
        if self.obs_mode not in OBS_MODES:
            raise ValueError(f"unknown obs mode {self.obs_mode!r}; valid: {', '.join(OBS_MODES)}")

    def resolved(self, task: str | None = None, episode_len: int | None = None) -> MOSDTConfig:
        """A copy with the task set and every task-dependent default (0 fields) filled in."""
        task = task or self.task
        student, teacher = default_layer_split(task)
        out = dataclasses.replace(self, task=task, episode_len=episode_len or self.episode_len,
                                  student_layers=self.student_layers or student,
                                  teacher_layers=self.teacher_layers or teacher)
        out.kd_teacher_layers = self.kd_teacher_layers or out.student_layers + 1
        return out

    # --- what each variant switches (read by the model, the losses and the trainer) ---
    @property
    def tokens_per_step(self) -> int:
        """3 with the fused return-safety token (R ⊕ B), 4 with separate return and cost tokens."""
        return 4 if self.variant in ("no-se", "no-cbe") else 3

    @property
    def binary_cost(self) -> bool:
        """Eq. (7): the cost signal is B = [C > c]; False only without CBE (raw cost-to-go)."""
        return self.variant != "no-cbe"

    @property
    def sharing(self) -> str:
        """Student parameter sharing: ``full`` (one student), ``heads`` (per-agent action heads),
        ``projectors`` (per-agent feature projectors), ``transformer`` / ``encoders`` (per-agent copies of
        that part, the rest shared) or ``none`` (one student per agent)."""
        return {"partial-ps": "heads", "no-ps": "none", "no-psfp": "projectors", "no-pst": "transformer",
                "no-pse": "encoders"}.get(self.variant, "full")

    @property
    def loss_weights(self) -> tuple[float, float]:
        """(w_A, w_F) of Eq. (4) after the variant."""
        w_a = 0.0 if self.variant == "no-asd" else self.w_action
        w_f = 0.0 if self.variant == "no-fsd" else self.w_feature
        return w_a, w_f
