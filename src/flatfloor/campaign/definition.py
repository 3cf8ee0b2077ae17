"""A campaign: a scenario run N times, each run with its own draw of the dispersions.

Reproducibility
---------------
Run ``i``'s draws depend on the campaign seed, ``i`` and the dispersion's name only: the draw of
``plant.mass`` in run 17 comes from the generator seeded with
``SeedSequence(campaign_seed, spawn_key=(17, h("plant.mass")))`` (``h``: the first 8 bytes of the
name's SHA-256). No draw depends on worker order, on the number of workers, on the other
dispersions or on the number of runs: adding a dispersion, or extending a campaign from 100
to 200 runs, leaves every other draw as it was.

The config seed
---------------
A run's config ``seed`` (sensor noise) is the base config's (``--set seed=K``, default 0) unless
the campaign disperses it: ``--disperse seed`` gives every run a fresh seed drawn as above.

Configs
-------
Each run's config is the base config (built-in defaults ← ``--config`` files ← ``--set``,
layered by :func:`flatfloor.config.merge_layer` and :func:`flatfloor.config.apply_override`
as :func:`flatfloor.config.load_config` layers them) with the drawn values set on the raw
mapping before validation, exactly as if they were ``--set`` last; so ``plant`` keys still
default to ``platform`` keys (dispersing ``platform.mass`` moves the truth's mass too unless
``plant.mass`` is set). Relative ``floor.map`` paths are made absolute against the working
directory, so that workers anywhere read the same file.

A drawn ``type`` of a role's section (``--disperse modulator.type=choice(pwm, pwpf)``) is set
before the run's other draws, whatever the order of the ``--disperse`` options, and drops the
keys of the base config's type that the drawn one does not have, as ``--set modulator.type``
does. A dispersed key of a role's section must be a key of the type every run has: the base
config's type (set it with ``--config`` or ``--set modulator.type=...``), or, when the type
is dispersed with ``choice``, each type it can draw. Otherwise the campaign is refused before
anything runs, naming the key and the types it belongs to.
"""

from __future__ import annotations

import copy
import hashlib
import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from flatfloor._version import __version__
from flatfloor.campaign.criteria import Criterion, parse_criterion
from flatfloor.campaign.dispersion import Choice, Dispersion, Value, format_value, parse_dispersion
from flatfloor.campaign.errors import CampaignError
from flatfloor.campaign.floors import floor_for
from flatfloor.config import (
    PLUGIN_TAG,
    ROLE_TYPES,
    Config,
    apply_override,
    build_config,
    config_to_dict,
    load_config,
    merge_layer,
    parse_override,
    read_config_file,
)
from flatfloor.errors import ConfigError
from flatfloor.running.description import check_start_on_floor, check_timing
from flatfloor.scenarios import registry

MAX_RUNS = 100_000
"""The most runs of one campaign (the draws of all of them are checked before any runs)."""

__all__ = ["Campaign", "ResolvedCampaign", "RunSpec", "resolve", "JOURNAL_FORMAT"]

JOURNAL_FORMAT = 1
"""Version of the campaign fingerprint and journal layout."""

# list keys that are None by default and then mean "one neutral value per thruster"
_PER_THRUSTER_NEUTRAL: dict[str, float] = {
    "plant.thruster_force_scale": 1.0,
    "plant.thruster_angle_error_deg": 0.0,
}


@dataclass(frozen=True)
class Campaign:
    """What to run.

    Parameters
    ----------
    scenario : one of :func:`flatfloor.scenarios.registry.names`.
    runs : number of runs N (runs 0 … N−1).
    dispersions : parsed ``--disperse`` expressions, in column order.
    criteria : success criteria, ANDed.
    seed : the campaign seed (≥ 0) from which every draw derives.
    config_files, overrides : the base config, as for ``flatfloor run``.
    """

    scenario: str
    runs: int
    dispersions: tuple[Dispersion, ...] = ()
    criteria: tuple[Criterion, ...] = ()
    seed: int = 0
    config_files: tuple[str, ...] = ()
    overrides: tuple[str, ...] = ()

    @classmethod
    def from_text(
        cls,
        scenario: str,
        runs: int,
        disperse: Sequence[str] = (),
        success: Sequence[str] = (),
        seed: int = 0,
        config_files: Sequence[str] = (),
        overrides: Sequence[str] = (),
    ) -> Campaign:
        """Build a campaign from the command line's strings (parsing every expression)."""
        return cls(
            scenario,
            runs,
            tuple(parse_dispersion(t) for t in disperse),
            tuple(parse_criterion(t) for t in success),
            seed,
            tuple(str(f) for f in config_files),
            tuple(overrides),
        )


@dataclass(frozen=True)
class RunSpec:
    """One run, ready to execute anywhere.

    ``values`` maps each dispersed column (e.g. ``plant.mass``,
    ``plant.thruster_force_scale[3]``; not ``seed``) to the value drawn; ``config`` is the
    validated config with those values applied.
    """

    index: int
    scenario: str
    seed: int
    values: dict[str, Value]
    config: Config
    key: str = ""  # a name unique to this campaign and run (Dask task key)


@dataclass
class _Slot:
    """How one dispersion lands in the config: a scalar, a whole list drawn element-wise, or
    one element of a list."""

    disp: Dispersion
    columns: list[str]
    length: int | None = None  # draw this many values (element-wise)
    base_list: list[Any] | None = None  # the list one element of which is set


def _name_hash(name: str) -> int:
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "little")


def run_rng(campaign_seed: int, run: int, name: str) -> np.random.Generator:
    """The generator of one dispersion's draw in one run (see the module docstring)."""
    return np.random.default_rng(
        np.random.SeedSequence(campaign_seed, spawn_key=(run, _name_hash(name)))
    )


def _raw_config(files: Sequence[str], overrides: Sequence[str]) -> dict[str, Any]:
    """The merged, unvalidated mapping that :func:`load_config` validates, layered as it
    layers it (called after it succeeded, so every file reads and every override parses)."""
    raw: dict[str, Any] = {}
    for f in files:
        raw = merge_layer(raw, read_config_file(Path(f)))
    for text in overrides:
        keys, value = parse_override(text)
        apply_override(raw, keys, value)
    return raw


def _is_role_type(d: Dispersion) -> bool:
    """Whether ``d`` draws the ``type`` of a role's section (set before the other draws)."""
    return len(d.path) == 2 and d.path[0] in ROLE_TYPES and d.path[1] == "type"


def _absolute_map(raw: dict[str, Any]) -> None:
    floor = raw.get("floor")
    if isinstance(floor, dict):
        m = floor.get("map")
        if isinstance(m, str) and m not in ("flat", "default"):
            floor["map"] = str((Path.cwd() / Path(m).expanduser()).resolve())


def _shown_types(tags: Sequence[str]) -> str:
    shown = ["plug-in types" if t == PLUGIN_TAG else repr(t) for t in tags]
    return ", ".join(shown) if shown else "no type"


def _base_value(cfg: Config, d: Dispersion, types: dict[str, list[Any]]) -> Any:
    """The base config's value of the key ``d`` disperses (``types``: each dispersed role
    type's ``choice`` options, by section). Of a role's section, the key must be one of the
    type each run has: the base config's, or each type a ``choice`` of types draws (then the
    value is that type's default).

    Raises
    ------
    CampaignError : the key belongs to another type than the runs' (naming it and whose).
    """
    key = d.key
    if key == "seed":
        return cfg.seed
    section, name, *sub = key.split(".")
    if section not in ROLE_TYPES:
        value = getattr(getattr(cfg, section), name)
        for part in sub:  # a key inside a sub-section: None if the sub-section is not set
            value = getattr(value, part, None) if value is not None else None
        return value
    role = ROLE_TYPES[section]
    base_type = getattr(cfg, section).type
    run_types = types.get(section, [base_type])
    lacking = [t for t in run_types if name not in role.models[role.tag(t)].model_fields]
    if lacking:
        owners = role.owners(name)
        example = next((t for t in owners if t != PLUGIN_TAG), "package.module:Class")
        if section in types:
            drawn = f" that --disperse {section}.type draws"
            fix = "draw only types that have it"
        else:
            drawn = ""
            fix = f"set the type first, e.g. --set {section}.type={example}"
        raise CampaignError(
            f"--disperse {d.source!r}: {key} is not a key of {section} type "
            f"{', '.join(dict.fromkeys(repr(t) for t in lacking))}{drawn} (it belongs to "
            f"{_shown_types(owners)}): a dispersed key must be a key of every run's {section} "
            f"type; {fix}"
        )
    if name in type(getattr(cfg, section)).model_fields:
        return getattr(getattr(cfg, section), name)
    model = role.models[role.tag(run_types[0])]
    return model.model_fields[name].get_default(call_default_factory=True)


def _canonical(data: Any) -> str:
    return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)


def _file_sha256(path: str) -> str | None:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


@dataclass
class ResolvedCampaign:
    """A campaign bound to its base config: columns, fingerprint, and each run's spec."""

    campaign: Campaign
    base_config: Config
    base_raw: dict[str, Any]
    slots: list[_Slot]
    columns: list[str]
    fingerprint: str
    identity: dict[str, Any] = field(default_factory=dict)

    def spec(self, i: int) -> RunSpec:
        """Run ``i``'s draws and validated config.

        Raises
        ------
        CampaignError : the draw violates the config schema (e.g. a negative mass), naming
            the run, the key, the value and the dispersion.
        """
        c = self.campaign
        raw = copy.deepcopy(self.base_raw)
        values: dict[str, Value] = {}
        seed = self.base_config.seed
        lists: dict[str, list[Any]] = {}
        drawn: list[str] = []
        sets: list[tuple[bool, list[str], Any]] = []
        for slot in self.slots:
            d = slot.disp
            v = d.dist.draw(run_rng(c.seed, i, d.name), slot.length)
            drawn.append(f"{d.name}={format_value(v)} from {d.dist}")
            if d.key == "seed":
                seed = v
            elif d.index is not None:
                target = lists.setdefault(d.key, list(slot.base_list or []))
                target[d.index] = v
                values[slot.columns[0]] = v
                v = target
            elif slot.length is not None:
                values.update(zip(slot.columns, v, strict=True))
            else:
                values[slot.columns[0]] = v
            sets.append((not _is_role_type(d), list(d.path), copy.deepcopy(v)))
        # a role's type first, as if --set before the other draws (whatever their order)
        for _, path, v in sorted(sets, key=lambda t: t[0]):
            apply_override(raw, path, v)
        _absolute_map(raw)
        try:
            cfg = build_config(raw, f"run {i}")
            check_start_on_floor(cfg, cfg.platform.to_platform())
            check_timing(registry.get(c.scenario), cfg)
        except ConfigError as e:
            raise CampaignError(
                f"--disperse: {e}; the config rejects this draw ({'; '.join(drawn)}): narrow "
                "the dispersion or bound it, e.g. truncnormal(mean, std, low, high)"
            ) from None
        return RunSpec(i, c.scenario, int(seed), values, cfg, f"flatfloor-{self.fingerprint}-{i}")

    def check_base(self) -> None:
        """Check the config without any draw as a run would be checked, so that what is
        wrong with it (a mission scenario without its file, a start off the floor) is
        reported as itself, not as a draw's fault.

        Raises
        ------
        CampaignError : one line naming the key.
        """
        cfg = self.base_config
        try:
            check_start_on_floor(cfg, cfg.platform.to_platform())
            check_timing(registry.get(self.campaign.scenario), cfg)
        except ConfigError as e:
            key = str(e).split(":", 1)[0]
            dispersed = [d.key for d in self.campaign.dispersions]
            if any(k == key or key.startswith(k + ".") or k.startswith(key + ".")
                   for k in dispersed):
                return  # the draws set it: each is checked as it is drawn
            raise CampaignError(f"{e}; in a sweep, give it with --set {key}=… or --config"
                                ) from None

    def validate(self, indices: Sequence[int] | None = None) -> None:
        """Check every run's draws (default all N) against the config schema, and load each
        distinct floor once: a bad draw or an unreadable height map is reported before
        anything runs. (The specs are not kept: :meth:`spec` makes one again in 0.2 ms.)"""
        self.check_base()
        seen: set[tuple[Any, ...]] = set()
        for i in range(self.campaign.runs) if indices is None else indices:
            f = self.spec(i).config.floor
            key = (f.map, f.size, f.height_range)
            if key not in seen:
                seen.add(key)
                floor_for(f)

    def header(self) -> dict[str, Any]:
        """The journal's first line: the fingerprint and what it is made of."""
        return {
            "type": "campaign",
            "format": JOURNAL_FORMAT,
            "fingerprint": self.fingerprint,
            **self.identity,
            "dispersions": [str(d) for d in self.campaign.dispersions],
            "flatfloor_version": __version__,
            "base_config": config_to_dict(self.base_config),
        }


def _slots(campaign: Campaign, cfg: Config) -> list[_Slot]:
    slots: list[_Slot] = []
    names: set[str] = set()
    whole: set[str] = set()
    indexed: set[str] = set()
    n_thrusters = len(cfg.plant.thruster_specs())
    types = {
        d.path[0]: list(d.dist.options)
        for d in campaign.dispersions
        if _is_role_type(d) and d.index is None and isinstance(d.dist, Choice)
    }
    for d in campaign.dispersions:
        if d.name in names:
            raise CampaignError(f"--disperse {d.source!r}: {d.name} is dispersed twice")
        names.add(d.name)
        (indexed if d.index is not None else whole).add(d.key)
        if d.key in whole and d.key in indexed:
            raise CampaignError(
                f"--disperse {d.source!r}: {d.key} is dispersed both whole and by element"
            )
        base = _base_value(cfg, d, types)
        if base is None and d.key in _PER_THRUSTER_NEUTRAL:
            base = [_PER_THRUSTER_NEUTRAL[d.key]] * n_thrusters
        is_list = isinstance(base, list | tuple)
        if d.index is not None:
            if not is_list:
                raise CampaignError(
                    f"--disperse {d.source!r}: {d.key} has no list in the base config to set "
                    f"element {d.index} of (--set it first)"
                )
            if d.index >= len(base):
                raise CampaignError(
                    f"--disperse {d.source!r}: {d.key} has {len(base)} values, no element "
                    f"{d.index}"
                )
            slots.append(_Slot(d, [d.name], base_list=list(base)))
        elif d.key == "seed":
            slots.append(_Slot(d, []))
        elif is_list and d.dist.elementwise:
            slots.append(_Slot(d, [f"{d.key}[{j}]" for j in range(len(base))], len(base)))
        else:
            slots.append(_Slot(d, [d.name]))
    return slots


def resolve(campaign: Campaign) -> ResolvedCampaign:
    """Load the base config, lay out the columns and compute the campaign fingerprint.

    The fingerprint covers the scenario, the campaign seed, the dispersions (canonical form,
    in any order), the validated base config and the bytes of every height-map file it can
    use; not the number of runs, the criteria, or how the campaign is executed.

    Raises
    ------
    CampaignError, ConfigError : a bad scenario, run count, seed, config or dispersion.
    """
    c = campaign
    if c.scenario not in registry.names():
        raise CampaignError(
            f"unknown scenario {c.scenario!r} (have {', '.join(registry.names())})")
    if c.runs < 1:
        raise CampaignError(f"--runs {c.runs}: a campaign needs at least one run")
    if c.runs > MAX_RUNS:
        raise CampaignError(f"--runs {c.runs}: at most {MAX_RUNS} runs in one campaign (every "
                            "draw is checked before the first run; split larger ones by --seed)")
    if c.seed < 0:
        raise CampaignError(f"--seed {c.seed}: the campaign seed must be 0 or more")
    base = load_config(list(c.config_files), list(c.overrides))
    raw = _raw_config(c.config_files, c.overrides)
    if build_config(copy.deepcopy(raw)) != base:  # pragma: no cover - guards against drift
        raise RuntimeError("internal: the campaign's config assembly differs from load_config")
    _absolute_map(raw)
    base = build_config(copy.deepcopy(raw))
    slots = _slots(c, base)
    columns = [col for s in slots for col in s.columns]
    maps = {base.floor.map}
    for d in c.dispersions:
        if d.key == "floor.map":
            for opt in getattr(d.dist, "options", ()):
                probe = {"floor": {"map": opt}}
                _absolute_map(probe)
                maps.add(probe["floor"]["map"])
    floor_files = {
        m: _file_sha256(m) for m in sorted(str(m) for m in maps) if m not in ("flat", "default")
    }
    identity = {
        "scenario": c.scenario,
        "seed": c.seed,
        "base_config_sha256": hashlib.sha256(
            _canonical(config_to_dict(base)).encode()
        ).hexdigest(),
        "floor_files": floor_files,
    }
    fp_data = {
        "format": JOURNAL_FORMAT,
        **identity,
        "dispersions": sorted(str(d) for d in c.dispersions),
    }
    fingerprint = hashlib.sha256(_canonical(fp_data).encode()).hexdigest()[:16]
    return ResolvedCampaign(c, base, raw, slots, columns, fingerprint, identity)
