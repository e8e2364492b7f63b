"""A training recipe: several train.py runs in order, each starting from an earlier one's agent,
and optionally a gated agent of their results, reproduced by one command:

    python train.py --recipe agents/recipes/NAME.yml --out runs/NAME

A recipe is a YAML mapping (parsed safely, never evaluated):

- ``stages``: a mapping from stage name to ``{"flags": {...}, "checkpoint": STEPS}``. ``flags``
  are train.py's flags by their field names (``init_from``, ``total_timesteps``, ...); an
  ``init_from`` that names an earlier stage starts from that stage's agent. ``checkpoint``
  (optional) makes the stage's agent its checkpoint at that many steps, as chosen on the
  validation figures its run logs, instead of the model saved at its end.
- ``gated`` (optional): the experts of a gated agent (``agents.gated``) by role (``power_off``,
  ``power_on``, ``power_off_first``, ``power_on_down``), each a stage name or an agent folder,
  and its thresholds (``pedal_below``, ``first_gear_ratio``, ``first_pedal_below``,
  ``down_pedal_min``).

Stage ``s`` trains into ``OUT/stages/s``; the agent is ``OUT/agent``: the gated agent, or a copy
of the last stage's agent. A stage whose run has finished is not trained again, so a recipe
that was interrupted continues from its first unfinished stage, which trains again from its
start.
"""

from __future__ import annotations

import dataclasses
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

GATE_ROLES = ("power_off", "power_on", "power_off_first", "power_on_down")
GATE_SETTINGS = ("pedal_below", "first_gear_ratio", "first_pedal_below", "down_pedal_min")
# Flags the recipe sets itself, per stage.
RECIPE_FLAGS = ("out", "overwrite", "resume", "recipe")


@dataclass(frozen=True)
class Stage:
    name: str
    flags: dict[str, Any]
    checkpoint: int | None = None


@dataclass(frozen=True)
class Recipe:
    stages: tuple[Stage, ...]
    gate: dict[str, str] = field(default_factory=dict)
    """role -> stage name or agent folder"""
    gate_settings: dict[str, float] = field(default_factory=dict)


def load(path: Path, flag_names: tuple[str, ...]) -> Recipe:
    """The recipe in ``path``, checked: its keys, stage names, flags (among ``flag_names``, not
    one the recipe sets), ``init_from`` stages defined earlier, checkpoints and the gate's roles.
    Raises ``ValueError`` naming the file and the key."""
    from agents.folder import read_yaml

    data = read_yaml(path, "recipe")
    if not isinstance(data, dict) or set(data) - {"stages", "gated"} or not isinstance(data.get("stages"), dict):
        raise ValueError(f"{path}: a recipe is a mapping with 'stages' (a mapping of stage names) and optionally "
                         "'gated'")
    stages: list[Stage] = []
    for name, body in data["stages"].items():
        where = f"{path}: stage {name!r}"
        if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
            raise ValueError(f"{where}: a stage name is letters, digits, '_', '.' or '-'")
        if not isinstance(body, dict) or set(body) - {"flags", "checkpoint"} or not isinstance(body.get("flags"), dict):
            raise ValueError(f"{where}: a stage is a mapping with 'flags' (a mapping) and optionally 'checkpoint'")
        flags = body["flags"]
        unknown = sorted(set(flags) - set(flag_names), key=str)
        if unknown:
            raise ValueError(f"{where}: unknown flag(s) {unknown}; use train.py's flags by their field names")
        own = sorted(set(flags) & set(RECIPE_FLAGS))
        if own:
            raise ValueError(f"{where}: the recipe sets {own} itself")
        checkpoint = body.get("checkpoint")
        if checkpoint is not None and (isinstance(checkpoint, bool) or not isinstance(checkpoint, int)
                                       or checkpoint < 1):
            raise ValueError(f"{where}: checkpoint must be a step count >= 1, got {checkpoint!r}")
        source = flags.get("init_from")
        if isinstance(source, str) and source in data["stages"] and source not in [s.name for s in stages]:
            raise ValueError(f"{where}: init_from names stage {source!r}, which does not come before it")
        stages.append(Stage(name, dict(flags), checkpoint))
    if not stages:
        raise ValueError(f"{path}: 'stages' is empty")
    gated = data.get("gated") or {}
    if not isinstance(gated, dict) or set(gated) - set(GATE_ROLES) - set(GATE_SETTINGS):
        raise ValueError(f"{path}: 'gated' maps roles ({', '.join(GATE_ROLES)}) to stages or folders, and may set "
                         f"{', '.join(GATE_SETTINGS)}")
    roles = {k: v for k, v in gated.items() if k in GATE_ROLES}
    if gated and not {"power_off", "power_on"} <= set(roles):
        raise ValueError(f"{path}: 'gated' needs at least power_off and power_on")
    if not all(isinstance(v, str) for v in roles.values()):
        raise ValueError(f"{path}: each expert of 'gated' is a stage name or an agent folder")
    settings = {k: v for k, v in gated.items() if k in GATE_SETTINGS}
    return Recipe(tuple(stages), roles, settings)


def stage_argv(stage: Stage, agents: dict[str, Path], out: Path) -> list[str]:
    """train.py's command line of ``stage``, with earlier stages' names in ``init_from``
    replaced by their agents (``agents``), training into ``out``."""
    from agents.flags import to_argv

    flags = {k: str(agents[v]) if k == "init_from" and v in agents else v for k, v in stage.flags.items()}
    return [*to_argv(flags), "--out", str(out)]


def run(path: Path, out: Path, train_stage: Any) -> Path:
    """Every stage of the recipe in ``path`` in order, each ``train_stage(argv)`` (train.py's
    command line of the stage, into ``OUT/stages/<name>``; a finished one is kept), then the
    agent into ``OUT/agent``; the agent folder. ``ValueError`` naming the file or stage."""
    from agents.config import Args
    from agents.folder import CONFIG_FILE, copy_agent
    from agents.gated import write_gated
    from agents.sb3_loading import export_checkpoint
    from agents.training import finished

    plan = load(path, tuple(f.name for f in dataclasses.fields(Args)))
    agent = out / "agent"
    if agent.exists():
        raise ValueError(f"--out {out}: its agent folder {agent} exists already; choose another --out")
    agents: dict[str, Path] = {}
    for stage in plan.stages:
        run_dir = out / "stages" / stage.name
        if not finished(run_dir):
            train_stage(stage_argv(stage, agents, run_dir) + (["--overwrite"] if run_dir.exists() else []))
        agents[stage.name] = run_dir
        if stage.checkpoint is not None:
            chosen = run_dir.with_name(f"{stage.name}_at_{stage.checkpoint}")
            if not (chosen / CONFIG_FILE).is_file():
                try:
                    export_checkpoint(run_dir, stage.checkpoint, chosen)
                except ValueError as e:
                    raise ValueError(f"{path}: stage {stage.name!r}: {e}") from None
            agents[stage.name] = chosen
    if plan.gate:
        experts = {role: agents.get(value, Path(value)) for role, value in plan.gate.items()}  # a stage's, or a folder
        try:
            write_gated(agent, **experts, **plan.gate_settings)
        except ValueError as e:
            raise ValueError(f"{path}: gated: {e}") from None
    else:
        agent.mkdir(parents=True)
        copy_agent(agents[plan.stages[-1].name], agent)
    return agent
