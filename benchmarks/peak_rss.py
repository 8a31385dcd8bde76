"""Peak resident memory (RSS) of a Python snippet, run in a fresh process of its own.

The child runs the snippet with this checkout's ``vpi_marl`` first on the path, then
reports its own high-water mark of resident memory (``VmHWM`` in ``/proc/self/status``,
Linux: the whole process, the interpreter and its imports included). Not ``getrusage``'s
``ru_maxrss``: Linux keeps it across ``execve``, so a child started from a large process
reports the parent's peak (measured: 526 MiB for ``pass`` from a parent holding 500 MiB,
against 11 MiB in ``VmHWM``). Run on its own::

    python benchmarks/peak_rss.py "import numpy as np; a = np.ones((4096, 101, 4))"
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

REPOSITORY = Path(__file__).resolve().parent.parent
MARKER = "peak_rss_kib"
#: Source of ``vm_hwm_kib()``, for a child's code: the process's own VmHWM [KiB] (Linux).
VM_HWM_SOURCE = """
def vm_hwm_kib():
    with open("/proc/self/status") as status:
        return next(int(line.split()[1]) for line in status if line.startswith("VmHWM:"))
"""
#: The child: the snippet (argv[1]) as ``__main__`` (``sys.exit(0)`` in it is an end too),
#: then its VmHWM [KiB] on the last line.
CHILD = f"""
import sys
{VM_HWM_SOURCE}
try:
    exec(compile(sys.argv[1], "<snippet>", "exec"), {{"__name__": "__main__"}})
except SystemExit as end:
    if end.code not in (None, 0):
        raise
print("\\n{MARKER}", vm_hwm_kib())
"""


def peak_rss_mib(code: str) -> float:
    """Peak RSS [MiB] of a fresh Python process that runs ``code`` and exits."""
    if not isinstance(code, str) or not code.strip():
        raise ValueError(f"code must be a non-empty str of Python, got {code!r}")
    path = os.pathsep.join(filter(None, [str(REPOSITORY), os.environ.get("PYTHONPATH")]))
    result = subprocess.run(
        [sys.executable, "-c", CHILD, code],
        capture_output=True,
        text=True,
        check=False,
        env={**os.environ, "PYTHONPATH": path},
    )
    last = result.stdout.strip().splitlines()[-1:] if result.returncode == 0 else []
    if not last or not last[0].startswith(MARKER):
        raise RuntimeError(
            f"the snippet did not run to its end (exit code {result.returncode}): "
            f"{result.stderr.strip()[-2000:] or 'no error output'}"
        )
    return float(last[0].split()[1]) / 1024


def main() -> None:
    """Print the peak RSS of the snippet given as the argument."""
    if len(sys.argv) != 2:
        raise SystemExit(f"usage: {sys.argv[0]} CODE")
    print(f"peak RSS {peak_rss_mib(sys.argv[1]):.1f} MiB")


if __name__ == "__main__":
    main()
