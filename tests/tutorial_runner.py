"""Run the code of one tutorial page (``docs/tutorials/*.md``) as its reader would.

Usage: ``python tests/tutorial_runner.py PAGE.md`` in an empty working directory.

A page is MyST Markdown. Its fenced blocks run in the order they appear, in one namespace, so a
block may use what an earlier one defined:

- `` ```python `` whose first line starts with ``>>>``: a doctest (the printed output is
  checked, whitespace normalised, ``...`` as the ellipsis);
- any other `` ```python `` block: executed as a script;
- `` ```console ``: every line starting with ``$ `` is a shell command, run in the working
  directory; it must exit with status 0 (its output is shown to the reader, not checked);
- `` ```{code-block} LANG `` with a ``:caption: NAME`` option: a file the tutorial writes,
  saved as ``NAME`` in the working directory before the blocks after it run;
- any other block (``text``, ``toml``, ...) is prose.

The exit status is 0 when every block ran; otherwise the failing block's line in the page and
the error are printed.
"""

from __future__ import annotations

import doctest
import os
import re
import shlex
import subprocess
import sys
import traceback
from pathlib import Path

FENCE = re.compile(
    r"^(?P<ticks>`{3,})(?P<info>[^\n`]*)\n(?P<body>.*?)^(?P=ticks)[ \t]*$", re.M | re.S
)


def blocks(text: str) -> list[tuple[int, str, dict[str, str], str]]:
    """The fenced blocks of ``text``: (line, language, options, body)."""
    found = []
    for m in FENCE.finditer(text):
        info = m.group("info").strip()
        body = m.group("body")
        options: dict[str, str] = {}
        directive = re.fullmatch(r"\{code-block\}\s*(\S+)", info)
        language = directive.group(1) if directive else info.split(" ")[0]
        if directive:
            lines = body.split("\n")
            while lines and lines[0].startswith(":"):
                key, _, value = lines.pop(0)[1:].partition(":")
                options[key.strip()] = value.strip()
            body = "\n".join(lines).lstrip("\n")
        found.append((text.count("\n", 0, m.start()) + 1, language, options, body))
    return found


def run_page(page: Path) -> int:
    namespace: dict[str, object] = {"__name__": "__main__"}
    runner = doctest.DocTestRunner(
        optionflags=doctest.NORMALIZE_WHITESPACE | doctest.ELLIPSIS, verbose=False
    )
    parser = doctest.DocTestParser()
    for line, language, options, body in blocks(page.read_text()):
        where = f"{page.name}:{line}"
        try:
            if "caption" in options:
                Path(options["caption"]).write_text(body)
            elif language == "python" and body.lstrip().startswith(">>>"):
                test = parser.get_doctest(body, namespace, where, str(page), line)
                result = runner.run(test, clear_globs=False)
                namespace.update(test.globs)  # get_doctest works on a copy
                if result.failed:
                    print(f"{where}: doctest failed", file=sys.stderr)
                    return 1
            elif language == "python":
                exec(compile(body, where, "exec"), namespace)
            elif language == "console":
                for i, command in enumerate(body.splitlines()):
                    if not command.startswith("$ "):
                        continue
                    at = f"{page.name}:{line + 1 + i}"  # the command's own line
                    print(f"{at}: {command}", flush=True)
                    done = subprocess.run(command[2:], shell=True, check=False)
                    if done.returncode != 0:
                        print(
                            f"{at}: {shlex.quote(command[2:])} exited with status "
                            f"{done.returncode}",
                            file=sys.stderr,
                        )
                        return 1
        except Exception:
            print(f"{where}: the block raised", file=sys.stderr)
            traceback.print_exc()
            return 1
    return 0


if __name__ == "__main__":
    os.environ.setdefault("MPLBACKEND", "Agg")
    sys.exit(run_page(Path(sys.argv[1]).resolve()))
