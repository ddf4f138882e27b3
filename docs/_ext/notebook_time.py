"""Execute a MyST notebook outside Sphinx and print where its time goes.

    python docs/_ext/notebook_time.py docs/tutorials/robot_workflow.md

Runs the notebook's code cells in a fresh kernel (in the notebook's folder, as myst-nb
does), prints each cell's wall time and, at the end, the kernel's CPU time: its own and
that of the children it waited for (the C build, the study's workers). Not a Sphinx
extension; it reads the notebook as myst-nb reads it.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import nbformat
from myst_nb.core.read import read_myst_markdown_notebook
from nbclient import NotebookClient

CPU_CELL = """\
import resource
own = resource.getrusage(resource.RUSAGE_SELF)
kids = resource.getrusage(resource.RUSAGE_CHILDREN)
print(f"CPU: kernel {own.ru_utime + own.ru_stime:.1f} s, "
      f"its children {kids.ru_utime + kids.ru_stime:.1f} s")
"""


def main(path: Path) -> None:
    nb = read_myst_markdown_notebook(path.read_text(encoding="utf-8"))
    nb.cells.append(nbformat.v4.new_code_cell(CPU_CELL))
    client = NotebookClient(
        nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(path.parent)}}
    )
    t0 = time.perf_counter()
    with client.setup_kernel():
        for i, cell in enumerate(nb.cells):
            if cell.cell_type != "code":
                continue
            t = time.perf_counter()
            client.execute_cell(cell, i)
            print(
                f"cell {i:2d} {time.perf_counter() - t:7.2f} s  {cell.source.splitlines()[0][:60]}"
            )
    print(f"total {time.perf_counter() - t0:.1f} s wall")
    print("".join(o.get("text", "") for o in nb.cells[-1].outputs).strip())


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    main(Path(sys.argv[1]).resolve())
