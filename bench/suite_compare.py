"""Terrain suites side by side: a lever against its baseline, one seed against another.

  python bench/suite_compare.py base=bench/results/X/suite/rough.json lever=OUT/suite/seed0_budget600.json \\
      --out compare.md

Each NAME=PATH is a terrain suite's JSON: `catwarp eval --suite` output, or a time_to_walk.json /
train_eval summary.json whose rows or `suite` hold one (a time_to_walk.json gives one column per
row, NAME/ROW). Writes OUT (markdown; printed too): per kind, the worst falls on the levels up to
the medium one, the medium level's v_xy error, its signed forward error (v_x - v_x^des, where
the suite has it), its yaw-rate error and the policy's asymmetry there (`asymmetry`, Eq. 5's
|| mu(s) - M_a mu(M_s s) || on the suite's states), then the protocol's falls, the falls after
the kick, the trials a tile and the verdict, one column per suite: as the suite judged itself and
as today's verdict (catwarp.suite.terrain_passed) judges its figures, so that suites from before a
target was added compare with the ones after, and that verdict on the paper's four kinds alone.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import pathlib
import sys


def suites_in(name: str, payload: dict) -> dict[str, dict]:
  """{column name: suite result} of one JSON: a suite itself, a summary's `suite`, or each row of a
  time_to_walk table that carries its suite's cases and terrain."""
  if "terrain" in payload and "cases" in payload:
    return {name: payload}
  if isinstance(payload.get("suite"), dict) and "terrain" in payload["suite"]:
    return {name: payload["suite"]}
  rows = {k: r for k, r in payload.get("rows", {}).items() if r.get("terrain")}
  if rows:
    trials = payload.get("suite", {}).get("tile_trials")
    return {f"{name}/{k}": {**r, "config": {"tile_trials": trials}} for k, r in rows.items()}
  raise ValueError(f"{name}: no terrain suite in it (a catwarp eval --suite JSON, a summary or a time_to_walk table)")


def _pct(x) -> str:
  return "-" if x is None or x != x else f"{100 * x:.1f} %"


def _num(x, fmt: str) -> str:
  return "-" if x is None or x != x else format(x, fmt)


def compare(suites: dict[str, dict]) -> str:
  """The markdown table of `suites` ({name: suite result}), kinds of the first one in its order."""
  first = next(iter(suites.values()))["terrain"]
  kinds, medium = list(first["by_kind"]), first["medium_level"]
  names = list(suites)
  lines = [
    "| | " + " | ".join(names) + " |",
    "|---|" + "---:|" * len(names),
  ]

  def row(label: str, cell) -> None:
    lines.append(f"| {label} | " + " | ".join(cell(suites[n]) for n in names) + " |")

  def tile(s: dict, kind: str) -> dict | None:
    return s["terrain"]["by_kind"].get(kind)

  def worst(s: dict, kind: str) -> str:
    t = tile(s, kind)
    return _pct(max(t["falls"][: medium + 1])) if t else "-"

  def error(s: dict, kind: str) -> str:
    t = tile(s, kind)
    return _num(t["v_xy_error"][medium], ".3f") if t else "-"

  def yaw(s: dict, kind: str) -> str:
    """The medium tile's yaw-rate error: the table's, else its case's (results before the table had it)."""
    t = tile(s, kind)
    if t and "yaw_rate_error" in t:
      return _num(t["yaw_rate_error"][medium], ".3f")
    c = next((c for c in s["cases"] if c["name"] == f"{kind} L{medium}"), {})
    return _num(c.get("yaw_rate_error"), ".3f")

  def asym(s: dict, kind: str) -> str:
    """The medium tile's policy asymmetry (the suite's `asymmetry`; "-" in suites before it)."""
    c = next((c for c in s["cases"] if c["name"] == f"{kind} L{medium}"), {})
    return _num(c.get("asymmetry"), ".3f")

  def bias(s: dict, kind: str) -> str:
    """The medium tile's v_x - v_x^des: the table's v_x_bias, else its case's v_error_mean."""
    t = tile(s, kind)
    if t and "v_x_bias" in t:
      return _num(t["v_x_bias"][medium], "+.3f")
    c = next((c for c in s["cases"] if c["name"] == f"{kind} L{medium}"), {})
    return _num(c["v_error_mean"][0], "+.3f") if "v_error_mean" in c else "-"

  for kind in kinds:
    row(f"{kind}: worst falls L0-L{medium}", lambda s, k=kind: worst(s, k))
    row(f"{kind}: L{medium} v_xy error", lambda s, k=kind: error(s, k))
    row(f"{kind}: L{medium} v_x - v_x^des", lambda s, k=kind: bias(s, k))
    row(f"{kind}: L{medium} yaw-rate error", lambda s, k=kind: yaw(s, k))
    row(f"{kind}: L{medium} policy asymmetry", lambda s, k=kind: asym(s, k))

  def case(s: dict, pred) -> dict:
    return next((c for c in s["cases"] if pred(c)), {})

  row("protocol falls", lambda s: _pct(case(s, lambda c: c["name"] == "paper protocol").get("falls")))
  row("falls after the kick", lambda s: _pct(case(s, lambda c: "falls_after_push" in c).get("falls_after_push")))
  # the kick's verdict reads both (suite.kick_falls): a kick the robot fell before does not pass
  row("falls before the kick", lambda s: _pct(case(s, lambda c: "falls_after_push" in c).get("falls_before_push")))
  row("trials a tile", lambda s: str((s.get("config") or {}).get("tile_trials") or "-"))
  row(
    "targets met", lambda s: f"{sum(bool(v) for k, v in s['passed'].items() if k != 'walks')} of {len(s['passed']) - 1}"
  )
  row("walks", lambda s: "yes" if s["passed"]["walks"] else "no")

  def judged_now(s: dict, only: tuple[str, ...] | None = None) -> dict:
    """The suite's figures (of the kinds in `only`, all without) judged by today's verdict
    (suite.terrain_passed), its own limits kept: a suite from before a target was added is judged
    by it too."""
    from catwarp.suite import SuiteConfig, kick_falls, terrain_passed

    table = {}
    for kind, t in s["terrain"]["by_kind"].items():
      if only is not None and kind not in only:
        continue
      yaw = t.get("yaw_rate_error")
      if yaw is None:  # an older table: its cases have it
        by_level = {c["name"]: c.get("yaw_rate_error", math.nan) for c in s["cases"]}
        yaw = [by_level.get(f"{kind} L{lv}", math.nan) for lv in range(len(t["falls"]))]
      table[kind] = {**t, "yaw_rate_error": yaw}
    if not table:
      return {}
    cfg = dataclasses.replace(SuiteConfig(), **(s.get("targets") or {}))
    protocol = case(s, lambda c: c["name"] == "paper protocol").get("falls", math.nan)
    push = kick_falls(case(s, lambda c: "falls_after_push" in c))
    return terrain_passed(table, medium, protocol, push, cfg)

  def met(passed: dict) -> str:
    return f"{sum(passed[k] for k in passed if k != 'walks')} of {len(passed) - 1}" if passed else "-"

  def on_paper_kinds(s: dict) -> str:
    from catwarp.suite import PAPER_KINDS

    passed = judged_now(s, PAPER_KINDS)
    return f"{'yes' if passed['walks'] else 'no'} ({met(passed)})" if passed else "-"

  row("targets met, judged now", lambda s: met(judged_now(s)))
  row("walks on the paper's kinds alone, judged now", on_paper_kinds)
  return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
  p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
  p.add_argument("suites", nargs="+", metavar="NAME=PATH")
  p.add_argument("--out", default=None, help="the markdown file (default: print only)")
  a = p.parse_args(argv)
  suites: dict[str, dict] = {}
  for item in a.suites:
    name, sep, path = item.partition("=")
    if not sep or not name or not path:
      p.error(f"{item!r}: give NAME=PATH")
    if not pathlib.Path(path).is_file():
      p.error(f"{item}: {path} does not exist")
    try:
      payload = json.loads(pathlib.Path(path).read_text())
    except json.JSONDecodeError as e:
      p.error(f"{item}: not JSON ({e})")
    try:
      suites.update(suites_in(name, payload))
    except ValueError as e:
      p.error(str(e))
  table = compare(suites)
  print(table, end="")
  if a.out:
    pathlib.Path(a.out).write_text(table)
  return 0


if __name__ == "__main__":
  sys.exit(main())
