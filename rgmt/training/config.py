"""The training configuration: one dataclass per component, presets, and command-line overrides.

Every field of every section is a flag named by its path (``--ppo.lr 3e-4``,
``--env.reward.body_pos_sigma 0.25``, ``--run.num-envs`` is spelt ``--run.num_envs``). Presets
set a consistent group of fields first; flags override them; the resolved config is saved in the
run folder and in every checkpoint, and ``TrainConfig.from_dict`` rebuilds it for ``--resume``.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import functools
import inspect
import io
import json
import re
import textwrap
import tokenize
import types
import typing
from dataclasses import dataclass, field
from typing import Any, get_args, get_origin, get_type_hints

from rgmt.envs.config import G1TrackingEnvConfig
from rgmt.envs.sim import SIM_BACKENDS
from rgmt.errors import FlagValueError, check_choice, check_range
from rgmt.modules.actor_critic import COMMAND_ENCODERS, HISTORY_ENCODERS, ModelConfig
from rgmt.objectives.curriculum import CurriculumConfig
from rgmt.objectives.ppo import PPOConfig
from rgmt.transforms import TransformsConfig


@dataclass
class RunConfig:
    """What to train on, where, for how long, and what to write."""

    name: str = "train"
    run_dir: str = ""  # "" = runs/<name>-<timestamp>
    motions: tuple[str, ...] = ()  # files/folders/.pt library; () = the bundled clips
    # train on every clip and its left-right mirror image too (rgmt.motion.mirror): twice the gaits
    mirror_motions: bool = False
    device: str = "cpu"  # the learner's (policy, GAE, PPO); under torchrun "cuda" = cuda:<LOCAL_RANK>
    env_device: str = ""  # the simulator's, env's and transforms' ("" = device); cpu + device cuda = CPU sim, GPU learner
    seed: int = 0  # under torchrun each rank uses seed + rank
    num_envs: int = 128  # per process (per rank under torchrun)
    iterations: int = 300  # the length every schedule (assist, recovery ramp, KL anneal) is measured against
    # end after this iteration (0 = at ``iterations``), with a checkpoint, the schedules still measured
    # against ``iterations``: a stage stopped early keeps the curriculum it would have had
    stop_at: int = 0
    checkpoint_every: int = 50
    logger: str = "wandb"  # wandb | csv | none
    wandb_mode: str = "offline"  # offline needs no account; "online" to sync
    wandb_project: str = "rgmt"
    progress: bool = True
    evaluate: bool = True  # success / MPJPE vs the zero-residual policy at the end
    eval_seeds: int = 2  # evaluation rollouts per segment (seeds 0..n-1 of the noise streams)
    eval_segment_s: float = 10.0  # long clips are evaluated in segments of at most this length
    eval_max_segments_per_clip: int = 0  # 0 = every segment (whole clips)
    torch_threads: int = 0  # 0 = torch's default
    dist_timeout_s: float = 600.0  # under torchrun: a collective waiting longer than this ends the job
    # fine-tune: start the actor (and the critic, where the checkpoint has one) from this checkpoint's
    # weights (a run's or a release's, same arch and model config); optimiser, lr, start sampler,
    # curriculum and iteration start fresh, and its samples and hours count in this run's cost
    init_from: str = ""
    # with init_from: also take the checkpoint's Adam moments and adaptive learning rate, for a new
    # stage of the same run with changed settings. A fresh Adam's first update moves every weight
    # by about lr (measured from a LAFAN1 walking checkpoint: KL 0.73 against a target of 0.045)
    init_optimizer: bool = False


@dataclass
class ArchitectureConfig:
    """Which encoders the actor uses (names from rgmt.modules)."""

    history_encoder: str = "causal_transformer"
    command_encoder: str = "cross_attention"


@dataclass
class TrainConfig:
    """A whole training run: one section per component, each field a flag ``--SECTION.FIELD``."""

    run: RunConfig = field(default_factory=RunConfig)
    arch: ArchitectureConfig = field(default_factory=ArchitectureConfig)
    env: G1TrackingEnvConfig = field(default_factory=G1TrackingEnvConfig)
    # root-only layout: actor-only transform outputs stored once per collected step (rgmt.transforms.factory)
    transforms: TransformsConfig = field(default_factory=lambda: TransformsConfig(root_only=True))
    model: ModelConfig = field(default_factory=ModelConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    curriculum: CurriculumConfig = field(default_factory=CurriculumConfig)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2, sort_keys=False)

    @classmethod
    def from_dict(cls, data: dict) -> "TrainConfig":
        return _from_dict(cls, data)


# --------------------------------------------------------------------------------------- presets
def preset_smoke(cfg: TrainConfig) -> None:
    """Seconds: for tests and for checking an installation."""
    cfg.run.num_envs = 4
    cfg.run.iterations = 2
    cfg.run.checkpoint_every = 1
    cfg.run.eval_seeds = 1
    cfg.run.eval_segment_s = 0.4
    cfg.run.eval_max_segments_per_clip = 1
    cfg.ppo.steps_per_env = 8
    cfg.ppo.epochs = 1
    cfg.ppo.minibatches = 2
    cfg.model.n_embd = 32
    cfg.model.history_heads = 2
    cfg.model.command_heads = 2
    cfg.model.actor_hidden = (64, 64)
    cfg.model.critic_hidden = (64, 64)


def preset_cpu(cfg: TrainConfig) -> None:
    """The default: 12 to 14 minutes on 2 CPU cores with the bundled clips.

    What it changes from the defaults (the paper's and BeyondMimic's settings), and why, one line
    each; the runs that decided them are in ``docs/results/cpu-preset.md``:

    * half width (``n_embd`` 64), 256 envs, 280 iterations: on a CPU the learner's
      forward/backward pass limits the run;
    * initial action std 0.3 instead of 1.0: at std 1 the action-rate penalty outweighs the whole
      tracking reward and PPO learns to end episodes sooner;
    * ``ppo.target_kl`` 0.05 instead of 0.01: the KL grows as 1/std^2, so at std 0.3 the paper's
      target held the learning rate near 1e-4;
    * ``env.fall_recovery.probability`` 0.05 instead of 0.15: at 15 % recovery episodes took 37 %
      of the samples before the policy could track at all (the ``paper`` preset keeps 0.15);
    * ``env.reset.adaptive_sampling`` on: BeyondMimic's failure-weighted starts learned faster;
    * ``ppo.epochs`` 2 instead of 5: as good as 3 at 200 iterations and a third of the update's
      time saved, which buys the 280 iterations.
    """
    cfg.run.num_envs = 256
    cfg.run.iterations = 280
    cfg.run.checkpoint_every = 140
    cfg.ppo.epochs = 2
    cfg.ppo.target_kl = 0.05
    cfg.env.reset.adaptive_sampling = True
    cfg.env.fall_recovery.probability = 0.05
    cfg.model.init_log_std = -1.2  # std 0.30
    m = cfg.model
    m.n_embd = 64
    m.history_token_hidden = m.command_token_hidden = m.command_dyn_hidden = 64
    m.history_mlp_hidden = m.command_mlp_hidden = 256
    m.actor_hidden = (256, 128)
    m.critic_hidden = (256, 128)


def preset_corpus_cpu(cfg: TrainConfig) -> None:
    """A motion corpus on 2 CPU cores (hours, across sessions with ``--resume``): the cpu preset plus

    * ``transforms.ref_root_orientation``: the actor sees its heading error (not in the paper).
      LAFAN1's walks turn all the time and E_MPJPE keeps world axes, so a policy that can only
      turn open-loop drifts (TWIST2, which has no heading input: E_yaw 15.7 deg on subject 3's walks);
    * 8,000 iterations: 49 M samples, the budget of a cross-subject walking tracker (issue 23);
    * a checkpoint every 100 iterations (~5 min): a run stopped with its session loses little, and
      ``benchmarks/validation_curve.py`` draws the validation curve from the kept checkpoints.

    Workflow and results: ``docs/guides/corpus.md``.
    """
    preset_cpu(cfg)
    cfg.transforms.ref_root_orientation = True
    cfg.run.iterations = 8000
    cfg.run.checkpoint_every = 100


def preset_paper(cfg: TrainConfig) -> None:
    """The paper's scale: 5,680 parallel envs on one GPU, K = 9, L = 10."""
    cfg.run.num_envs = 5680
    cfg.run.iterations = 30000
    cfg.run.checkpoint_every = 500
    cfg.run.device = "cuda"
    cfg.env.sim = "warp"  # physics on the GPU too (MuJoCo Warp; rgmt[gpu])
    cfg.env.domain_randomization.enabled = True


PRESETS = {"smoke": preset_smoke, "cpu": preset_cpu, "corpus_cpu": preset_corpus_cpu, "paper": preset_paper}


# --------------------------------------------------------------------------------------- CLI
def _is_dataclass_type(tp) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _parse_bool(text: str) -> bool:
    t = text.strip().lower()
    if t in ("1", "true", "yes", "on"):
        return True
    if t in ("0", "false", "no", "off"):
        return False
    raise argparse.ArgumentTypeError(f"expected a boolean (true/false), got {text!r}")


def _scalar_parser(tp) -> typing.Callable[[str], Any]:
    if tp is bool:
        return _parse_bool
    if tp in (int, float, str):
        return tp
    args = get_args(tp)
    if get_origin(tp) in (typing.Union, types.UnionType):
        kinds = [a for a in args if a is not type(None)]

        def parse(text: str):
            if type(None) in args and text.lower() in ("none", "null"):
                return None
            for k in (bool, int, float):
                if k in kinds:
                    try:
                        return _scalar_parser(k)(text)
                    except (ValueError, argparse.ArgumentTypeError):
                        pass
            if str in kinds:
                return text
            raise argparse.ArgumentTypeError(f"cannot parse {text!r} as {tp}")

        return parse
    raise TypeError(f"unsupported config field type {tp}")


def _fields(cls) -> list[tuple[str, Any, Any]]:
    hints = get_type_hints(cls)
    return [(f.name, hints[f.name], f) for f in dataclasses.fields(cls)]


def _optional_sequence(tp) -> Any:
    """``tuple[X, ...]`` of ``tuple[X, ...] | None`` (a sequence field that may be None), else None."""
    if get_origin(tp) in (typing.Union, types.UnionType):
        kinds = [a for a in get_args(tp) if a is not type(None)]
        if len(kinds) == 1 and get_origin(kinds[0]) in (tuple, list):
            return kinds[0]
    return None


@functools.lru_cache(maxsize=None)
def field_comments(cls) -> dict[str, str]:
    """The comments written beside each field of a config dataclass (the lines just above it and
    the rest of its line), so ``--help`` says what a flag is for where the source says it.
    Empty where the source cannot be read (a frozen install)."""
    try:
        lines, _ = inspect.getsourcelines(cls)
    except (OSError, TypeError):
        return {}
    source = textwrap.dedent("".join(lines))
    comments: dict[int, str] = {}
    code_lines: set[int] = set()
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            comments[tok.start[0]] = tok.string.lstrip("#").strip()
        elif tok.type not in (tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT, tokenize.ENDMARKER):
            code_lines.add(tok.start[0])
    out = {}
    for node in ast.parse(source).body[0].body:
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        above, line = [], node.lineno - 1
        while line in comments and line not in code_lines:  # a comment block right above the field
            above.insert(0, comments[line])
            line -= 1
        beside = [comments[i] for i in range(node.lineno, node.end_lineno + 1) if i in comments]
        text = " ".join(above + beside)
        if text:
            out[node.target.id] = text
    return out


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Each default shown once: the config flags name the config's value (argparse's is None, which
    means "not given" and is not shown)."""

    def _get_help_string(self, action):
        text = action.help or ""
        return text if "(default:" in text or action.default is None else super()._get_help_string(action)


def _plain(text: str) -> str:
    """Source markup read in a terminal: ``:class:`~a.B``` -> B, ````x```` -> x, on one line."""
    text = re.sub(r":[a-z]+:`~?([^`]+)`", lambda m: m.group(1).rsplit(".", 1)[-1] if "~" in m.group(0) else m.group(1), text)
    return " ".join(text.replace("``", "").split())


def _summary(cls) -> str:
    """The first paragraph of a config class's docstring ("" for the one dataclass writes)."""
    doc = inspect.getdoc(cls) or ""
    if doc.startswith(cls.__name__ + "("):  # the signature dataclass writes where there is no docstring
        return ""
    return _plain(doc.split("\n\n")[0])


def add_config_arguments(parser: argparse.ArgumentParser, cfg: Any, prefix: str = "", group=None) -> None:
    """One ``--path.to.field`` flag per leaf field of the dataclass instance ``cfg``, its help the
    field's comment and its default the config's value; in ``--help`` one group per section,
    described by its class's docstring.

    A sequence field takes its values after the flag; one that may be None also takes ``none``."""
    notes = field_comments(type(cfg))
    target = group or parser
    for name, tp, _ in _fields(type(cfg)):
        value = getattr(cfg, name)
        path = f"{prefix}{name}"
        if _is_dataclass_type(tp):
            section = parser.add_argument_group(f"--{path}.*", _summary(tp).replace("%", "%%") or None)
            add_config_arguments(parser, value, prefix=path + ".", group=section)
            continue
        note = _plain(notes.get(name, "")).replace("%", "%%")  # argparse formats help with %
        optional = _optional_sequence(tp)
        origin = get_origin(optional or tp)
        if origin in (tuple, list):
            elem = get_args(optional or tp)[0] if get_args(optional or tp) else str
            parse = _scalar_parser(elem | None) if optional else _scalar_parser(elem)
            shown = "none" if value is None else " ".join(map(str, value)) or "none"
            target.add_argument(f"--{path}", nargs="*", type=parse, default=None,
                                metavar=elem.__name__.upper(), help=f"{note} (default: {shown})".lstrip())
        else:
            target.add_argument(f"--{path}", type=_scalar_parser(tp), default=None, metavar="VALUE",
                                help=f"{note} (default: {value})".lstrip())


def apply_overrides(cfg: Any, namespace: argparse.Namespace, prefix: str = "") -> list[str]:
    """Write every flag that was given into ``cfg``; returns the overridden paths."""
    changed = []
    for name, tp, _ in _fields(type(cfg)):
        path = f"{prefix}{name}"
        if _is_dataclass_type(tp):
            changed += apply_overrides(getattr(cfg, name), namespace, prefix=path + ".")
            continue
        value = getattr(namespace, path, None)
        if value is None:
            continue
        seq = _optional_sequence(tp) or tp
        if get_origin(seq) in (tuple, list):
            if seq is not tp and value == [None]:
                value = None  # --field none
            elif None in value:
                raise FlagValueError(f"--{path} is {value}", "on the command line", "'none' stands alone (the field is None)")
            else:
                value = tuple(value) if get_origin(seq) is tuple else list(value)
        setattr(cfg, name, value)
        changed.append(path)
    return changed


def _from_dict(cls, data: dict):
    kwargs = {}
    for name, tp, _ in _fields(cls):
        if name not in data:
            continue
        value = data[name]
        if _is_dataclass_type(tp):
            value = _from_dict(tp, value)
        elif get_origin(tp) is tuple and isinstance(value, list):
            value = tuple(value)
        kwargs[name] = value
    return cls(**kwargs)


def build_parser(description: str, defaults: TrainConfig) -> argparse.ArgumentParser:
    """The recipe's parser; ``defaults`` is the config its ``--help`` shows (recipe and preset applied)."""
    p = argparse.ArgumentParser(description=description, formatter_class=HelpFormatter)
    p.add_argument("--preset", choices=sorted(PRESETS), default="cpu", help="group of defaults applied before the flags")
    p.add_argument("--motions", nargs="+", default=None, metavar="PATH",
                   help="motion files or folders (any supported format) or a saved library .pt; default: bundled clips")
    p.add_argument("--run-dir", default=None, help="run folder (default runs/<recipe>-<timestamp>; checkpoints in DIR/checkpoints/)")
    p.add_argument("--device", default=None, help="cpu or cuda (same as --run.device)")
    p.add_argument("--env-device", default=None, help="the simulator and env's device, e.g. cpu with --device cuda (same as --run.env_device)")
    p.add_argument("--resume", default=None, metavar="CHECKPOINT", help="continue the run saved in this checkpoint")
    p.add_argument("--amend", action="store_true",
                   help="with --resume: flags may also change the reward, the fall-recovery share and window, the curriculum, "
                        "the entropy and KL target (config.AMENDABLE_FIELDS); the checkpoint records each change and its iteration")
    add_config_arguments(p, defaults)
    return p


def parse_config(argv: list[str] | None, defaults: TrainConfig, description: str = "") -> tuple[TrainConfig, argparse.Namespace]:
    """Recipe defaults → preset → flags. Returns the resolved config and the parsed namespace.
    ``--help`` shows the defaults of the preset given (``cpu`` when none is)."""
    first = argparse.ArgumentParser(add_help=False)
    first.add_argument("--preset", choices=sorted(PRESETS), default="cpu")
    preset = first.parse_known_args(argv)[0].preset
    cfg = TrainConfig.from_dict(defaults.to_dict())
    PRESETS[preset](cfg)
    _reapply_recipe_choices(cfg, defaults)
    ns = build_parser(description, cfg).parse_args(argv)
    ns.overridden = apply_overrides(cfg, ns)
    if ns.motions is not None:
        cfg.run.motions = tuple(ns.motions)
    if ns.run_dir is not None:
        cfg.run.run_dir = ns.run_dir
    if ns.device is not None:
        cfg.run.device = ns.device
    if ns.env_device is not None:
        cfg.run.env_device = ns.env_device
    validate_config(cfg)
    return cfg, ns


LOGGERS = ("wandb", "csv", "none")


def validate_config(cfg: TrainConfig) -> None:
    """Refuse values no run can use, before anything is built: a count below 1, a rate or
    probability out of its range, a name that is not one of the choices. Each raises
    :class:`~rgmt.errors.FlagValueError` naming the flag and what it takes, which a recipe prints
    in one line (the alternative is a ZeroDivisionError or an empty batch minutes later).
    :func:`parse_config` calls it on the resolved config."""
    run, ppo, env = cfg.run, cfg.ppo, cfg.env
    for flag, value in (("--run.num_envs", run.num_envs), ("--run.iterations", run.iterations),
                        ("--run.checkpoint_every", run.checkpoint_every), ("--run.eval_seeds", run.eval_seeds),
                        ("--ppo.steps_per_env", ppo.steps_per_env), ("--ppo.epochs", ppo.epochs),
                        ("--ppo.minibatches", ppo.minibatches), ("--env.decimation", env.decimation)):
        check_range(flag, value, low=1)
    for flag, value in (("--run.stop_at", run.stop_at), ("--run.eval_max_segments_per_clip", run.eval_max_segments_per_clip),
                        ("--run.torch_threads", run.torch_threads), ("--env.num_threads", env.num_threads)):
        check_range(flag, value, low=0, hint="0: the default")
    for flag, value in (("--ppo.lr", ppo.lr), ("--ppo.clip_epsilon", ppo.clip_epsilon), ("--ppo.target_kl", ppo.target_kl),
                        ("--run.eval_segment_s", run.eval_segment_s), ("--run.dist_timeout_s", run.dist_timeout_s)):
        check_range(flag, float(value), low=0.0, low_open=True)
    for flag, value in (("--ppo.gamma", ppo.gamma), ("--ppo.lmbda", ppo.lmbda),
                        ("--env.fall_recovery.probability", env.fall_recovery.probability)):
        check_range(flag, float(value), low=0.0, high=1.0)
    lo, hi = env.action_delay_steps
    if not 0 <= lo <= hi:
        raise FlagValueError(f"--env.action_delay_steps is {lo} {hi}", "on the command line",
                             "give LO HI control steps with 0 <= LO <= HI (1 step = 20 ms at 50 Hz)")
    lo, hi = env.physics_delay_steps
    if not 0 <= lo <= hi <= env.decimation:
        raise FlagValueError(f"--env.physics_delay_steps is {lo} {hi}", "on the command line",
                             f"give LO HI physics steps with 0 <= LO <= HI <= --env.decimation ({env.decimation}; "
                             "1 step = 5 ms at 200 Hz); longer delays: --env.action_delay_steps")
    check_choice("--run.logger", run.logger, LOGGERS)
    check_choice("--arch.history_encoder", cfg.arch.history_encoder, HISTORY_ENCODERS)
    check_choice("--arch.command_encoder", cfg.arch.command_encoder, COMMAND_ENCODERS)
    check_choice("--env.sim", env.sim, sorted(SIM_BACKENDS))


# What a resumed run may change: how long it runs and what it writes. Only ``run.iterations`` also
# reaches what it learns: the schedules are measured against it (the trainer says so when it changes);
# ``run.stop_at`` ends a run early without that.
RESUMABLE_FIELDS = (
    "run.iterations", "run.stop_at", "run.checkpoint_every", "run.logger", "run.wandb_mode", "run.wandb_project", "run.progress",
    "run.evaluate", "run.eval_seeds", "run.eval_segment_s", "run.eval_max_segments_per_clip", "run.torch_threads",
    "run.dist_timeout_s",
    "env.num_threads",  # MuJoCo's batch steps each world alone: any thread count gives the same states (tests/test_sim_batch.py)
)


def resumable_flags(argv: list[str]) -> list[str]:
    """The flags of ``argv`` (each with its values) that a resume accepts (:data:`RESUMABLE_FIELDS`):
    what a driver of several runs passes on when one of them resumes rather than starts."""
    keep, i = [], 0
    while i < len(argv):
        j = i + 1
        while j < len(argv) and not argv[j].startswith("--"):
            j += 1
        if argv[i].removeprefix("--") in RESUMABLE_FIELDS:
            keep += argv[i:j]
        i = j
    return keep


# What ``--resume --amend`` may also change: what the run is paid for and how often it falls, not the
# shapes it saves (observations, model, batch) nor what an optimiser state assumes (the learning rate
# is the KL schedule's). A long run changes method here rather than start again; the checkpoint
# records each amendment with its iteration (``amendments``), so the change stays on the record.
AMENDABLE_PREFIXES = ("env.reward.", "curriculum.")
AMENDABLE_FIELDS = (
    "env.fall_recovery.probability", "env.fall_recovery.window_s", "env.fall_recovery.assist_force_max",
    "env.fall_recovery.get_up_reference", "env.fall_recovery.get_up_motions", "env.fall_recovery.get_up_nearest",
    "ppo.entropy_coeff", "ppo.target_kl",
)


def amendable(path: str) -> bool:
    return path in AMENDABLE_FIELDS or path.startswith(AMENDABLE_PREFIXES)


def resume_overrides(cfg: TrainConfig, overridden: list[str], amend: bool = False) -> dict[str, Any]:
    """The flags given with ``--resume`` as ``{path: value}``; a flag that would change what the
    run learns (``--ppo.lr``, ``--env.*``...) is an error rather than silently ignored, unless
    ``amend`` (``--amend``) and the field is one a run may change mid-way (:func:`amendable`)."""
    bad = [p for p in overridden if p not in RESUMABLE_FIELDS and not (amend and amendable(p))]
    if bad:
        may = [p for p in bad if amendable(p)]
        hint = (f"; {', '.join('--' + p for p in may)} may change with --amend (recorded in the checkpoint)" if may else "")
        raise FlagValueError(f"--resume continues the run with its saved config; these flags cannot change it: "
                             f"{', '.join('--' + p for p in bad)} (may change: {', '.join('--' + p for p in RESUMABLE_FIELDS)}){hint}")
    return {path: getattr(*_owner(cfg, path)) for path in overridden}


def amendment(cfg: TrainConfig, overrides: dict[str, Any]) -> dict[str, list]:
    """``{path: [saved, new]}`` for each override that changes what the run learns (the rest of
    ``overrides`` only changes how long it runs or what it writes)."""
    changes = {}
    for path, value in overrides.items():
        if path in RESUMABLE_FIELDS:
            continue
        old = getattr(*_owner(cfg, path))
        if old != value:
            changes[path] = [old, value]
    return changes


def apply_resume_overrides(cfg: TrainConfig, overrides: dict[str, Any]) -> None:
    for path, value in overrides.items():
        setattr(*_owner(cfg, path), value)


def _owner(cfg: Any, path: str) -> tuple[Any, str]:
    """(the section holding a dotted field, the field's name): ``"run.iterations"`` -> (cfg.run, "iterations")."""
    *parents, leaf = path.split(".")
    for name in parents:
        cfg = getattr(cfg, name)
    return cfg, leaf


def _reapply_recipe_choices(cfg: TrainConfig, recipe: TrainConfig) -> None:
    """A preset sets sizes and scale; the recipe's component choices always win over it."""
    cfg.arch = dataclasses.replace(recipe.arch)
    cfg.run.name = recipe.run.name
    cfg.env.fall_recovery.enabled = recipe.env.fall_recovery.enabled
