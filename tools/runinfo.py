"""The header line and table format of the tools' `--markdown` output.

Every table in docs/benchmarks.md starts with the line `header()` returns:
when it was measured, on what machine, with which Kajiya commit and which
Cycles, so a table pasted from a tool's output says where it came from.
"""

import datetime
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def cpu_model():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    import platform
    return platform.processor() or platform.machine() or "unknown CPU"


def git_commit():
    """The short commit of the tree this tool runs from, '+modified' when
    the core or the add-on differ from it (the figures are then not that
    commit's)."""
    def git(*a):
        return subprocess.run(["git", "-C", ROOT, *a], capture_output=True, text=True, timeout=10)
    try:
        head = git("rev-parse", "--short", "HEAD")
        if head.returncode:
            return "unknown commit"
        dirty = git("status", "--porcelain", "--untracked-files=no", "--", "addon").stdout.strip()
        return head.stdout.strip() + ("+modified" if dirty else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown commit"


def cycles_version():
    """Blender's version string when bpy is loaded, else bpy's package
    version (the tools that never import bpy need not pay for it)."""
    bpy = sys.modules.get("bpy")
    if bpy is not None:
        return bpy.app.version_string
    try:
        from importlib.metadata import version
        return version("bpy")
    except Exception:
        return "not installed"


def header(command=None):
    """One Markdown line: date, machine, Kajiya's commit, Cycles' version,
    load average; then the command, if given, as code."""
    now = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    line = (f"*{now}; {cpu_model()}, {os.cpu_count()} cores; Kajiya {git_commit()}; "
            f"Cycles {cycles_version()}; load average {os.getloadavg()[0]:.2f}.*")
    if command:
        line += f"\n\n`{command}`"
    return line


def command_line(tool, argv=None):
    """The command as run, with the tool's path relative to the repository."""
    args = sys.argv[1:] if argv is None else list(argv)
    return " ".join([tool] + args)


def md_table(head, rows):
    """A Markdown table; every column but the first right-aligned."""
    out = ["| " + " | ".join(str(h) for h in head) + " |",
           "|" + "|".join("---:" if i else "---" for i in range(len(head))) + "|"]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)
