"""Render the measured figures of the docs from their results files.

    python docs/render.py              rewrite every marked block of README.md, docs/*.md and
                                       the results folders' README.md files
    python docs/render.py --check      exit 1, naming each block that differs from its file
    python docs/render.py FILE.md ...  only these Markdown files

A figure in the docs is written once, in a results file under docs/results/ (CSV or JSON),
and the Markdown holds a marker that says how to render it. Two markers:

    <!-- results: docs/results/learned_rendezvous/results.csv policy=centralized,circumcenter cols=num_agents -->
    | ... the table, rewritten by this script ... |
    <!-- /results -->

    K = 100: <!-- figure: docs/results/learned_rendezvous/results.csv policy=centralized num_agents=100 format="{convergence_rate:.0f}%" -->100%<!-- /figure -->

The words after the file are shell-quoted ``key=value`` options.

Rows. A CSV file gives one row per line. A JSON file gives its list, or in an object the
entry named by ``key=`` (dotted for nested entries, default ``rows``): a list is the rows,
an object one row, a plain value the row ``{"value": ...}``; ``key=a,b`` joins the rows of
several entries and ``key=starts.*`` those of every entry of ``starts``, each row with the
field ``entry`` naming where it came from. ``{name}`` in the file's path
matches any folder or file name and becomes the field ``name`` of that file's rows
(``docs/results/controller_guard/{seed}/start_{start}/results.csv``); several files or
patterns joined by commas give their rows one after the other; every row also has the
field ``folder``, the name of its file's folder. Any other option
``FIELD=a,b`` keeps the rows whose FIELD is one of the values, and orders a pivot by them.

Tables (``results`` markers):
  default                   the table ``swarm-rl evaluate`` prints (its own ``format_table``)
  cols=FIELD[,FIELD]        one line per value of ``rows=FIELD[,FIELD]`` (default policy), one
                            column per value of the cols fields (combinations that some row
                            has, in the order of the filters or else of the rows); each cell is
                            ``cell=TEMPLATE``;
                            ``labels=a|b`` names the lines, ``headers=a|b`` the columns,
                            ``corner=TEXT`` the first header cell
  columns=T1|T2             one line per row, one column per template; ``headers=H1|H2``

Figures (``figure`` markers): ``format=TEMPLATE`` (default ``{value}``) of the one row
selected; with several rows, ``join=TEXT`` formats each and joins them, or
``pick=max:FIELD`` / ``pick=min:FIELD`` takes the row with the largest / smallest FIELD;
``count=FIELD>=NUMBER`` (or ``<=``, ``>``, ``<``) counts the rows that hold it
(``format="{count} of {total}"``; a NaN holds nothing); ``mean=FIELD`` averages FIELD over
the rows (``format="{mean:.0f}%"``; every row must have a number there).

A TEMPLATE is a Python format string over the row's fields (``{mean_time:.1f}``); a
missing value (NaN or an empty cell) renders as ``-``.
"""
from __future__ import annotations

import csv
import glob
import json
import math
import re
import shlex
import string
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DOCS = ("README.md", "docs/*.md")  # the user docs
NOTES = ("docs/results/**/README.md",)  # what each results folder holds, and how it was made
CELL = "{convergence_rate:.0f} / {mean_time:.1f}"
RESULTS = re.compile(r"<!-- results: (?P<spec>.*?) -->\n(?P<body>.*?)<!-- /results -->", re.S)
FIGURE = re.compile(r"<!-- figure: (?P<spec>.*?) -->(?P<body>[^<]*)<!-- /figure -->", re.S)
MARKER = re.compile(r"<!-- /?(results|figure)\b")
LAYOUT = {"key", "cols", "rows", "cell", "labels", "headers", "corner", "columns", "format", "join", "pick", "count",
          "mean"}
COMPARISONS = {">=": float.__ge__, "<=": float.__le__, ">": float.__gt__, "<": float.__lt__}


class RenderError(Exception):
    """A marker that cannot be rendered; the message names the Markdown file and line."""


class _Template(string.Formatter):
    def get_value(self, key, args, kwargs):
        key = str(key)  # "{1000}" names the field "1000", not a positional argument
        if key not in kwargs:
            raise RenderError(f"no field {key!r} (fields: {', '.join(map(str, kwargs))})")
        return kwargs[key]

    def format_field(self, value, spec):
        if value is None or (isinstance(value, float) and math.isnan(value)):
            return "-"
        return format(value, spec)


def fill(template: str, row: dict) -> str:
    try:
        return _Template().vformat(template, (), row)
    except (ValueError, TypeError, IndexError) as e:
        raise RenderError(f"template {template!r}: {e}") from None


def _value(text: str):
    if text == "":
        return math.nan
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def _json_rows(data, key: str | None, path: str) -> list[dict]:
    """The rows at ``key``: a dotted path, or several joined by commas (each row then gets
    the field ``entry``, the last part of its path); a part ``*`` takes every entry there."""
    if key is None:
        key = "rows" if isinstance(data, dict) else ""
    if "," in key or "*" in key:
        rows = []
        for one in key.split(","):
            head, star, tail = one.partition("*")
            node = _walk(data, head.rstrip("."), path) if head.rstrip(".") else data
            names = [n for n, v in node.items() if isinstance(v, (list, dict))] if star else [None]
            for name in names:
                sub = f"{head}{name}{tail}" if star else one
                rows += [{**r, "entry": sub.rstrip(".").split(".")[-1]} for r in _json_rows(data, sub, path)]
        return rows
    data = _walk(data, key, path)
    if isinstance(data, list):
        return [dict(r) for r in data]
    return [dict(data)] if isinstance(data, dict) else [{"value": data}]


def _walk(data, key: str, path: str):
    for part in filter(None, key.split(".")):
        if not isinstance(data, dict) or part not in data:
            raise RenderError(f"{path} has no entry {key!r}")
        data = data[part]
    return data


def read_rows(patterns: str, key: str | None, root: Path) -> list[dict]:
    """The rows of a results file, of every file its ``{name}`` wildcards match, or of
    several such patterns joined by commas, in that order."""
    rows = []
    for pattern in patterns.split(","):
        names = re.findall(r"\{(\w+)\}", pattern)
        regex = re.compile(re.sub(r"\\\{(\w+)\\\}", r"(?P<\1>[^/]+)", re.escape(pattern)) + r"\Z")
        paths = sorted(glob.glob(re.sub(r"\{\w+\}", "*", pattern), root_dir=root)) if names else [pattern]
        if not paths or not (root / paths[0]).is_file():
            raise RenderError(f"no results file {pattern}")
        for rel in paths:
            fields = regex.match(rel).groupdict() if names else {}
            text = (root / rel).read_text()
            if rel.endswith(".csv"):
                found = []
                for line, r in enumerate(csv.DictReader(text.splitlines()), 2):
                    if None in r or None in r.values():  # more or fewer cells than the header
                        raise RenderError(f"{rel}:{line}: a row with another number of cells than the header")
                    found.append({k: _value(v) for k, v in r.items()})
            else:
                found = _json_rows(json.loads(text), key, rel)
            rows += [{**r, **fields, "folder": Path(rel).parent.name} for r in found]
    return rows


def _same(a, b: str) -> bool:
    try:
        return float(a) == float(b)
    except (TypeError, ValueError):
        return str(a) == b


def select(rows: list[dict], filters: dict[str, str], source: str) -> list[dict]:
    for field, wanted in filters.items():
        if rows and field not in rows[0]:
            raise RenderError(f"{source} has no column {field!r} (columns: {', '.join(rows[0])})")
        values = wanted.split(",")
        rows = [r for r in rows if any(_same(r.get(field), v) for v in values)]
    if not rows:
        raise RenderError(f"no row of {source} matches {' '.join(f'{k}={v}' for k, v in filters.items())}")
    return rows


def _order(rows: list[dict], field: str, filters: dict[str, str]) -> list:
    values = list(dict.fromkeys(r[field] for r in rows))
    if field in filters:
        wanted = filters[field].split(",")
        values.sort(key=lambda v: next(i for i, w in enumerate(wanted) if _same(v, w)))
    return values


def _markdown(head: list[str], lines: list[list[str]]) -> str:
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    return "\n".join(out + ["| " + " | ".join(cells) + " |" for cells in lines])


def _keys(rows: list[dict], fields: list[str], filters: dict[str, str]) -> list[tuple]:
    """The value combinations of ``fields`` that some row has, each field in its order."""
    keys = [()]
    for field in fields:
        keys = [k + (v,) for k in keys for v in _order(rows, field, filters)]
    present = {tuple(r[f] for f in fields) for r in rows}
    return [k for k in keys if k in present]


def pivot(rows: list[dict], opts: dict[str, str], filters: dict[str, str]) -> str:
    line_fields, col_fields = opts.get("rows", "policy").split(","), opts["cols"].split(",")
    for field in line_fields + col_fields:
        if field not in rows[0]:
            raise RenderError(f"no column {field!r} to pivot on (columns: {', '.join(rows[0])})")
    lines, cols = _keys(rows, line_fields, filters), _keys(rows, col_fields, filters)
    labels = opts["labels"].split("|") if "labels" in opts else [" ".join(map(str, k)) for k in lines]
    headers = opts["headers"].split("|") if "headers" in opts else [
        " ".join(f"K = {v}" if f == "num_agents" else str(v) for f, v in zip(col_fields, c)) for c in cols]
    if len(labels) != len(lines) or len(headers) != len(cols):
        raise RenderError(f"{len(labels)} labels for {len(lines)} lines, {len(headers)} headers for {len(cols)} columns")
    table = []
    for line, label in zip(lines, labels):
        cells = [label]
        for col in cols:
            match = [r for r in rows if tuple(r[f] for f in line_fields) == line and tuple(r[f] for f in col_fields) == col]
            if len(match) > 1:
                raise RenderError(f"{len(match)} rows for the cell {dict(zip(line_fields, line))} {dict(zip(col_fields, col))}")
            cells.append(fill(opts.get("cell", CELL), match[0]) if match else "")
        table.append(cells)
    return _markdown([opts.get("corner", "")] + headers, table)


def table(rows: list[dict], opts: dict[str, str], filters: dict[str, str]) -> str:
    if "cols" in opts:
        return pivot(rows, opts, filters)
    if "columns" in opts:
        templates = opts["columns"].split("|")
        headers = opts.get("headers", "|".join(templates)).split("|")
        if len(headers) != len(templates):
            raise RenderError(f"{len(headers)} headers for {len(templates)} columns")
        return _markdown(headers, [[fill(t, r) for t in templates] for r in rows])
    from swarm_rl.evaluation.evaluate import format_table  # the table the CLI prints

    try:
        return format_table(rows)
    except KeyError as e:
        raise RenderError(f"not an evaluate table: no column {e}") from None


def figure(rows: list[dict], opts: dict[str, str]) -> str:
    template = opts.get("format", "{value}")
    if "count" in opts:  # count=FIELD>=NUMBER: how many of the rows hold it ({count} of {total})
        rows = [_count(rows, opts["count"])]
        template = opts.get("format", "{count}")
    if "mean" in opts:  # mean=FIELD: its average over the rows ({mean}, over {total} rows)
        rows = [_mean(rows, opts["mean"])]
        template = opts.get("format", "{mean}")
    if "pick" in opts:
        how, _, field = opts["pick"].partition(":")
        if how not in ("min", "max") or not field:
            raise RenderError(f"pick={opts['pick']}: give pick=min:FIELD or pick=max:FIELD")
        known = [r for r in rows if not (isinstance(r.get(field), float) and math.isnan(r[field]))]
        if not known:
            raise RenderError(f"pick: no row has a value of {field!r}")
        rows = [(min if how == "min" else max)(known, key=lambda r: r[field])]
    if len(rows) > 1 and "join" not in opts:
        raise RenderError(f"{len(rows)} rows match a figure; narrow the selection, or give join= or pick=")
    return opts.get("join", "").join(fill(template, r) for r in rows)


def _count(rows: list[dict], condition: str) -> dict:
    for op in sorted(COMPARISONS, key=len, reverse=True):
        field, sep, number = condition.partition(op)
        if sep:
            break
    else:
        raise RenderError(f"count={condition}: give count=FIELD>=NUMBER (or <=, >, <)")
    try:
        bound = float(number)
    except ValueError:
        raise RenderError(f"count={condition}: {number!r} is not a number") from None
    _require_field(rows, field, "count")
    held = sum(1 for r in rows if isinstance(r[field], (int, float)) and COMPARISONS[op](float(r[field]), bound))
    return {"count": held, "total": len(rows)}


def _require_field(rows: list[dict], field: str, option: str) -> None:
    if rows and field not in rows[0]:
        raise RenderError(f"{option}: no field {field!r} (fields: {', '.join(rows[0])})")


def _mean(rows: list[dict], field: str) -> dict:
    _require_field(rows, field, "mean")
    values = [r[field] for r in rows]
    if not all(isinstance(v, (int, float)) and not math.isnan(v) for v in values):
        raise RenderError(f"mean={field}: a row has no number there")
    return {"mean": sum(values) / len(values), "total": len(values)}


def render_block(kind: str, spec: str, root: Path) -> str:
    try:
        words = shlex.split(spec)
    except ValueError as e:
        raise RenderError(f"bad marker options ({e})") from None
    if not words or "=" in words[0]:
        raise RenderError("a marker starts with its results file")
    opts = {}
    for word in words[1:]:
        name, sep, value = word.partition("=")
        if not sep or not name:
            raise RenderError(f"bad option {word!r}: give key=value")
        opts[name] = value
    filters = {k: v for k, v in opts.items() if k not in LAYOUT}
    rows = select(read_rows(words[0], opts.get("key"), root), filters, words[0])
    return table(rows, opts, filters) if kind == "results" else figure(rows, opts)


def render_text(text: str, where: str, root: Path = ROOT) -> tuple[str, list[tuple[int, str]]]:
    """The text with every block rendered, and (line, what) for each block that differs."""
    def line_of(pos: int) -> int:
        return text.count("\n", 0, pos) + 1

    blocks = sorted([("results", m) for m in RESULTS.finditer(text)] + [("figure", m) for m in FIGURE.finditer(text)],
                    key=lambda b: b[1].start())
    for m in MARKER.finditer(text):
        if not any(b.start() <= m.start() < b.end() for _, b in blocks):
            raise RenderError(f"{where}:{line_of(m.start())}: marker without its other half "
                              f"(<!-- {m[1]}: FILE ... --> ... <!-- /{m[1]} -->)")
    out, stale, last = [], [], 0
    for kind, m in blocks:
        if m.start() < last:
            raise RenderError(f"{where}:{line_of(m.start())}: a marker inside another block")
        try:
            body = render_block(kind, m["spec"], root) + ("\n" if kind == "results" else "")
        except RenderError as e:
            raise RenderError(f"{where}:{line_of(m.start())}: {e}") from None
        if body != m["body"]:
            stale.append((line_of(m.start()), f"{kind} {m['spec'].split()[0]}: {_difference(m['body'], body)}"))
        out += [text[last:m.start("body")], body]
        last = m.end("body")
    return "".join(out) + text[last:], stale


def _difference(old: str, new: str) -> str:
    """The first line where the doc and the rendering differ, both quoted."""
    had, got = old.strip().splitlines(), new.strip().splitlines()
    i = next((i for i, (a, b) in enumerate(zip(had, got)) if a != b), min(len(had), len(got)))
    quote = lambda lines: repr(lines[i]) if i < len(lines) else "nothing"
    return f"the doc has {quote(had)}, the file gives {quote(got)}"


def docs(root: Path = ROOT, *, notes: bool = True) -> list[Path]:
    """The Markdown files whose markers this script renders: the user docs, and with
    ``notes`` the results folders' READMEs."""
    return sorted(p for pattern in DOCS + (NOTES if notes else ()) for p in root.glob(pattern))


def main(argv: list[str]) -> int:
    check = "--check" in argv
    paths = [Path(a) for a in argv if a != "--check"] or docs()
    problems = []
    try:
        for path in paths:
            text = path.read_text()
            new, stale = render_text(text, str(path))
            problems += [f"{path}:{line}: stale {what}" for line, what in stale]
            if not check and new != text:
                path.write_text(new)
    except (RenderError, OSError) as e:
        print(f"render: {e}", file=sys.stderr)
        return 2
    if check:
        print("\n".join(problems) if problems else f"render: {len(paths)} files, every block equals its results file")
        return 1 if problems else 0
    print(f"render: {len(problems)} blocks rewritten in {len(paths)} files")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
