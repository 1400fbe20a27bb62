"""Sweep configs: a base training config, overrides and axes, expanded to runs.

A sweep config is a YAML file (``swarm_rl/configs/sweeps/comm_size.yaml``)::

    base: ../sweep_rendezvous.yaml    # optional: a training config (relative to this file);
                                      # without it every run reads configs/<task>.yaml
    overrides: [train.iterations=250] # optional: key=value for every run, as on the train line
    axes:                             # every combination is one run, the first axis outermost
      seed: [0, 1, 2]
      comm_size: [0, 1, 2, 3, 5, 10, 25]
    name: n{comm_size}_seed{seed}     # optional run-folder name over the axes' last key parts

Every run is ``swarm-rl train OVERRIDES`` with ``OVERRIDES`` = the sweep's overrides, then
one ``key=value`` per axis, then ``logger.out_dir=OUT/NAME``; :func:`expand` validates every
run's config before anything trains, each error one line naming the file, run and field.
"""

from __future__ import annotations

import itertools
import json
import string
from dataclasses import dataclass, field
from pathlib import Path

from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from swarm_rl.tasks.base import CONFIG_DIR
from swarm_rl.trainers.config import load_config

FIELDS = ("base", "overrides", "axes", "name")
OWNED = "logger.out_dir"  # set by the sweep, one folder per run


@dataclass(frozen=True)
class Sweep:
    """A parsed sweep config (``where`` names it in errors)."""

    axes: dict[str, list]  # config key -> its values
    overrides: tuple[str, ...] = ()
    base: dict | None = None  # the base training config's content (None: configs/<task>.yaml)
    name: str | None = None  # run-folder template; default: one "<key><value>" per axis
    where: str = "sweep"


@dataclass(frozen=True)
class Run:
    """One run of a sweep: everything a fresh process (or a Ray worker) needs."""

    name: str
    values: dict  # axis key -> this run's value
    overrides: tuple[str, ...]  # the ``swarm-rl train`` line, logger.out_dir last
    base: dict | None
    out_dir: Path
    config: dict = field(compare=False)  # the validated config, to recognise a folder's run
    threads: int = 1  # train.threads: CPUs a Ray task asks for


def render(value) -> str:
    """An override's value as ``swarm-rl train`` parses it back (strings bare where safe)."""
    if isinstance(value, str):
        try:
            if OmegaConf.from_dotlist([f"v={value}"]).v == value:
                return value
        except OmegaConfBaseException:
            pass
    return json.dumps(value)


def _fail(where: str, name: str, rule: str, value) -> None:
    raise ValueError(f"{where}: field {name} {rule}, got {value!r}")


def parse_sweep(data, *, where: str = "sweep", folder: Path | None = None) -> Sweep:
    """A :class:`Sweep` from a sweep config's plain content; ``folder`` resolves ``base``."""
    if not isinstance(data, dict):
        raise ValueError(f"{where}: a sweep config must be a mapping with fields {', '.join(FIELDS)}")
    unknown = [k for k in data if k not in FIELDS]
    if unknown:
        raise ValueError(f"{where}: unknown field {unknown[0]!r}; fields: {', '.join(FIELDS)}")
    axes = data.get("axes")
    if not isinstance(axes, dict) or not axes:
        _fail(where, "axes", "must map config keys to lists of values (e.g. seed: [0, 1])", axes)
    for key, values in axes.items():
        if not isinstance(key, str):
            _fail(where, "axes", "must have config keys (strings) as its keys", key)
        if not isinstance(values, list) or not values:
            _fail(where, f"axes.{key}", "must be a non-empty list", values)
        if len({render(v) for v in values}) != len(values):
            _fail(where, f"axes.{key}", "must not repeat a value", values)
    overrides = data.get("overrides") or []
    if not isinstance(overrides, list) or not all(isinstance(o, str) and "=" in o for o in overrides):
        _fail(where, "overrides", "must be a list of key=value strings", overrides)
    name = data.get("name")
    if name is not None and not isinstance(name, str):
        _fail(where, "name", "must be a string such as n{comm_size}_seed{seed}", name)
    return Sweep(axes=axes, overrides=tuple(overrides), base=_base(data.get("base"), where, folder),
                 name=name, where=where)


def _base(base, where: str, folder: Path | None) -> dict | None:
    if base is None:
        return None
    if not isinstance(base, str):
        _fail(where, "base", "must be the path of a training config", base)
    places = [Path(folder or ".") / base, CONFIG_DIR / base]
    path = next((p for p in places if p.is_file()), None)
    if path is None:
        raise ValueError(f"{where}: field base: no file {base!r} (looked in {', '.join(str(p.parent) for p in places)})")
    try:
        content = OmegaConf.to_container(OmegaConf.load(path))
    except Exception as error:  # noqa: BLE001 - OmegaConf passes PyYAML's parser errors on unwrapped
        raise ValueError(f"{where}: field base: {path} is not a YAML mapping ({str(error).splitlines()[0]})") from None
    if not isinstance(content, dict):
        raise ValueError(f"{where}: field base: {path} is not a YAML mapping")
    return content


def load_sweep(path: str | Path) -> Sweep:
    """The sweep config in ``path``, checked field by field."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"sweep config {str(path)!r} {'is a folder' if path.is_dir() else 'does not exist'}")
    try:
        data = OmegaConf.to_container(OmegaConf.load(path))
    except Exception as error:  # noqa: BLE001 - as in _base
        raise ValueError(f"sweep config {str(path)!r} is not valid YAML: {str(error).splitlines()[0]}") from None
    return parse_sweep(data, where=f"sweep config {str(path)!r}", folder=path.parent)


def _namer(sweep: Sweep):
    """``values -> run-folder name``: the template, or ``<key><value>`` joined by ``_``."""
    leaves = {key.rsplit(".", 1)[-1]: key for key in sweep.axes}
    if len(leaves) != len(sweep.axes):
        _fail(sweep.where, "axes", "must not have two keys ending in the same name", list(sweep.axes))
    if sweep.name is None:
        return lambda values: "_".join(f"{k.rsplit('.', 1)[-1]}{render(v)}" for k, v in values.items())
    try:
        used = {f for _, f, _, _ in string.Formatter().parse(sweep.name) if f is not None}
    except ValueError as error:
        _fail(sweep.where, "name", f"is not a format string ({error})", sweep.name)
    if not used <= set(leaves):
        _fail(sweep.where, "name", f"may only use the axes {{{'}, {'.join(leaves)}}}", sweep.name)

    def name_of(values: dict) -> str:
        try:
            return sweep.name.format(**{leaf: values[key] for leaf, key in leaves.items()})
        except (ValueError, TypeError) as error:  # a format spec that does not fit the value
            _fail(sweep.where, "name", f"cannot name the run {values} ({error})", sweep.name)

    return name_of


def expand(sweep: Sweep, out: str | Path) -> list[Run]:
    """Every run of ``sweep`` under the folder ``out``, each config validated."""
    out = Path(out)
    for key in [*sweep.axes, *(o.partition("=")[0] for o in sweep.overrides)]:
        if key == OWNED:
            raise ValueError(f"{sweep.where}: {OWNED} is set by the sweep (OUT/<run name>); use --out")
    name_of = _namer(sweep)
    runs, seen = [], {}
    for combo in itertools.product(*sweep.axes.values()):
        values = dict(zip(sweep.axes, combo))
        name = name_of(values)
        if not name or "/" in name or name.startswith("."):
            _fail(sweep.where, "name", "must give a plain folder name", name)
        if name in seen:
            _fail(sweep.where, "name", f"gives the folder {name!r} to two runs ({seen[name]} and {values})", sweep.name)
        seen[name] = values
        overrides = (*sweep.overrides, *(f"{k}={render(v)}" for k, v in values.items()), f"{OWNED}={out / name}")
        try:
            cfg = load_config(list(overrides), base=sweep.base)
        except ValueError as error:
            raise ValueError(f"{sweep.where}, run {name}: {error}") from None
        runs.append(Run(name=name, values=values, overrides=overrides, base=sweep.base, out_dir=out / name,
                        config=OmegaConf.to_container(cfg), threads=cfg.train.threads))
    return runs
