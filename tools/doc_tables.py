#!/usr/bin/env python3
"""Tables in the documents that a command writes from the committed summaries.

    python3 tools/doc_tables.py [--write] README.md docs/RESULTS.md

A generated table sits between two markers naming the command that prints it:

    <!-- generated: python3 tools/attempts_table.py docs/results/attempts-scale -->
    | point | attempt 1 | ...
    <!-- /generated -->

Without --write every block is checked: the command is run from the
repository root and its output must equal the block (up to surrounding blank
lines); each difference is reported and the exit code is 1. With --write the
blocks are replaced by the commands' output. Only `python3 tools/<name>.py`
commands run, so a document cannot run anything else. tests/tests/doc_tables.rs
runs the check in the test suite, so a table cannot drift from its summaries.
"""
import difflib
import os
import re
import shlex
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# Markers at the start of a line; the command on the opening marker's line.
BLOCK = re.compile(r"^<!-- generated: ([^\n]+?) -->\n(.*?)^<!-- /generated -->", re.S | re.M)


def run(command):
    argv = shlex.split(command)
    if len(argv) < 2 or argv[0] != "python3" or not re.fullmatch(r"tools/[a-z_]+\.py", argv[1]):
        raise SystemExit(f"not a table command (python3 tools/<name>.py ...): {command}")
    out = subprocess.run([sys.executable, *argv[1:]], cwd=ROOT, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"`{command}` failed: {out.stderr.strip()}")
    return out.stdout.strip()


def main():
    args = sys.argv[1:]
    write = "--write" in args
    files = [a for a in args if a != "--write"]
    if not files:
        raise SystemExit(__doc__)
    bad, blocks = 0, 0
    for path in files:
        text = open(path, encoding="utf-8").read()

        def replace(m):
            nonlocal bad, blocks
            blocks += 1
            command, body = m.group(1), m.group(2).strip()
            want = run(command)
            if body != want:
                bad += 1
                if not write:
                    diff = difflib.unified_diff(body.splitlines(), want.splitlines(), "document", "command", lineterm="")
                    print(f"{path}: the table of `{command}` differs from its summaries:")
                    print("\n".join(diff))
            return f"<!-- generated: {command} -->\n{want}\n<!-- /generated -->"

        new = BLOCK.sub(replace, text)
        if write and new != text:
            with open(path + ".tmp", "w", encoding="utf-8") as f:
                f.write(new)
            os.replace(path + ".tmp", path)
    verb = "rewrote" if write else "differ"
    print(f"{blocks} generated tables, {bad} {verb}")
    sys.exit(1 if bad and not write else 0)


if __name__ == "__main__":
    main()
