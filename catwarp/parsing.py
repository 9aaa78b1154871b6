"""Command lines through tyro, with every rejected input turned into one line naming the option.

tyro reports a parse failure to a registered hook (`tyro._errors.on_parse_error`, tyro 1.0, pinned)
as a structured event before drawing its error box; the hook below raises ParseError with one
line built from that event (the option, what was wrong with it), so nothing is read back from
tyro's drawing. `catwarp train` parses in two steps: the task (the first word, or the resumed
run's own), then that task's `Train[TaskConfig]`.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence

import tyro
from tyro import _errors as tyro_errors


class ParseError(ValueError):
  """A command line that tyro rejected, as one line."""


def _flag(argument) -> str:
  """The option of a tyro ArgumentDefinition as the user types it (--env.nworld)."""
  names = argument.lowered.name_or_flags
  return "/".join(names) if names else str(argument.lowered.metavar)


def one_line(event, unrecognized: Callable[[list[str], str], str] | None = None) -> str:
  """One line for a tyro parse-error event (`unrecognized(tokens, prog)` words the unknown-options case)."""
  if isinstance(event, tyro_errors.UnrecognizedArgs):
    if unrecognized:
      return unrecognized(event.tokens, event.prog)
    return f"unrecognized options: {', '.join(event.tokens)} ({event.prog} --help lists them)"
  if isinstance(event, tyro_errors.InstantiationFailure):
    where = _flag(event.argument) if event.argument is not None else "an option"
    return f"{where}: {event.message}"
  if isinstance(event, tyro_errors.InvalidChoice):
    return f"{_flag(event.argument)} must be one of {', '.join(event.choices)}, got {event.value!r}"
  if isinstance(event, tyro_errors.BadValue):
    if event.reason == "fixed":
      return f"{_flag(event.argument)} takes no value, got {event.offending_value!r}"
    nargs = event.argument.lowered.nargs
    wants = f"{nargs} values ({event.argument.lowered.metavar})" if isinstance(nargs, int) and nargs > 1 else "a value"
    return f"{_flag(event.argument)} needs {wants}"
  if isinstance(event, tyro_errors.MissingArgs):
    return "missing " + ", ".join(_flag(a.arg) for a in event.missing_arguments)
  if isinstance(event, tyro_errors.MissingSubcommand):
    got = f", got {event.found_token!r}" if event.found_token else ""
    return f"name a command: {event.prog} {{{', '.join(event.subcommand_spec.parser_from_name)}}}{got}"
  return f"{event.prog}: the command line was rejected ({type(event).__name__})"


def parse(
  target,
  args: Sequence[str],
  prog: str,
  default=None,
  description: str | None = None,
  unrecognized: Callable[[list[str], str], str] | None = None,
):
  """tyro.cli(target, ...) (or, for a dict of commands, one subcommand each); a rejected input
  raises ParseError (one line); --help prints and exits 0 as tyro does."""

  def hook(event) -> None:  # fired before tyro draws its box: the box is never drawn
    raise ParseError(one_line(event, unrecognized))

  with tyro_errors.on_parse_error(hook):
    if isinstance(target, dict):
      return tyro.extras.subcommand_cli_from_dict(target, args=list(args), prog=prog, description=description)
    kwargs = {"default": default} if default is not None else {}
    return tyro.cli(target, args=list(args), prog=prog, description=description, **kwargs)


@dataclasses.dataclass
class _ResumeOnly:
  resume: str | None = None


@dataclasses.dataclass
class TrainWithoutTask:
  """What `catwarp train` reads before it knows the task: a resumed run names it."""

  run: _ResumeOnly = dataclasses.field(default_factory=_ResumeOnly)
  task: str | None = None


def _raise(event) -> None:
  raise ParseError(one_line(event))


def resume_and_task(args: Sequence[str]) -> TrainWithoutTask:
  """--run.resume and --task among `args`, the other options left for the task's parse."""
  with tyro_errors.on_parse_error(_raise):
    found, _ = tyro.cli(
      TrainWithoutTask, args=list(args), return_unknown_args=True, add_help=False, console_outputs=False
    )
  return found
