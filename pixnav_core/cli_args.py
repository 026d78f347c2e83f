"""argparse pieces the three commands share: the parser (a usage error is one line), the help
formatter (defaults shown once, as typed), options whose default is a settings dataclass's
(``add_setting``: the dataclass is the one source of a default) and the argument types whose
refusals are usage errors (exit 2)."""

from __future__ import annotations

import argparse
import dataclasses
import sys


def typed_default(value) -> str:
    """A default as a user would type it: lists comma-joined (``easy,medium,hard``, ``0``)."""
    if isinstance(value, (list, tuple)):
        return ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value)
    return str(value)


class Parser(argparse.ArgumentParser):
    """argparse's parser with the toolkit's usage error: one line on stderr, ``PROG: error:
    MESSAGE (PROG --help: usage)``, exit 2, as every other error of the commands is one line
    (``cli_run``). Subcommand parsers are of the same class."""

    def error(self, message: str):
        print(f"{self.prog}: error: {' '.join(message.split())} ({self.prog} --help: usage)",
              file=sys.stderr, flush=True)
        sys.exit(2)


class HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Shows an option's default once, as it is typed: not for required options, flags, or options
    without one (None), and help texts that state it themselves keep their own."""

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default
        if ("default" in text or action.required or not action.option_strings or default is None
                or default is False or default is argparse.SUPPRESS):
            return text
        return f"{text} (default: {typed_default(default).replace('%', '%%')})"

    def _split_lines(self, text, width):
        import textwrap

        # names such as causal-ssm-rgb-pixnav stay whole on one line
        return textwrap.wrap(self._whitespace_matcher.sub(" ", text).strip(), width, break_on_hyphens=False)


def add_version(parser: argparse.ArgumentParser) -> None:
    """``--version``: ``PROG VERSION`` on stdout, the installed ``pixnav`` distribution's version."""
    import importlib.metadata

    try:
        version = importlib.metadata.version("pixnav")
    except importlib.metadata.PackageNotFoundError:
        version = "(not installed: pip install -e .)"
    parser.add_argument("--version", action="version", version=f"%(prog)s {version}",
                        help="print the toolkit's version and exit")


def setting_default(settings: type, name: str):
    """The default of field ``name`` of the dataclass ``settings`` (KeyError: no such field or no default)."""
    for f in dataclasses.fields(settings):
        if f.name == name:
            if f.default is not dataclasses.MISSING:
                return f.default
            if f.default_factory is not dataclasses.MISSING:
                return f.default_factory()
            break
    raise KeyError(f"{settings.__name__}.{name} has no default")


def add_setting(parser, settings: type, name: str, *flags: str, **kwargs) -> argparse.Action:
    """``parser.add_argument`` for field ``name`` of ``settings``: flag ``--name-with-dashes`` (or
    ``flags``), ``dest`` the field's name, and the field's default unless ``default`` is given."""
    kwargs.setdefault("default", setting_default(settings, name))
    return parser.add_argument(*(flags or (f"--{name.replace('_', '-')}",)), dest=name, **kwargs)


def int_at_least(minimum: int):
    """argparse type for an integer >= ``minimum``: anything else is a usage error (exit 2)."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {value}")
        return value

    return parse


positive_int, nonneg_int = int_at_least(1), int_at_least(0)


def resolution(text: str) -> tuple[int, int]:
    """argparse type for ``HxW`` (``120x160``) as (H, W), both positive."""
    try:
        h, w = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected HxW such as 120x160, got {text!r}") from None
    if h <= 0 or w <= 0:
        raise argparse.ArgumentTypeError(f"resolution must be positive, got {text!r}")
    return h, w


def difficulty_list(text: str) -> tuple[str, ...]:
    """``easy,medium`` as ("easy", "medium"): the --difficulties of pixnav-gen and make-benchmark."""
    return tuple(d.strip() for d in text.split(",") if d.strip())


def natural_key(text: str) -> tuple:
    """Sort key reading digit runs as numbers: ``procedural:1:2`` before ``procedural:1:10``."""
    import re

    return tuple(int(t) if t.isdigit() else t for t in re.split(r"(\d+)", text))
