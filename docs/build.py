"""Build the API documentation (pdoc) into a folder: ``python docs/build.py [OUT]`` (default ``docs/api``).

The packages' docstrings, plus the guide pages ``docs/guide/*.py`` (each includes a markdown page of
``docs/``: the conventions, the examples). Self-contained HTML: no network needed to read it.
"""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
PACKAGES = ("kinematics", "constraints", "planner", "experiments")


def build(out: str | Path) -> Path:
    """Write the documentation into ``out``; returns its ``index.html``."""
    import warnings

    import pdoc
    import pdoc.render

    # pdoc cannot evaluate the string annotations NamedTuple generates under `from __future__ import
    # annotations` (ForwardRef('Array') ...): it shows them as written; its warning about each is noise
    warnings.filterwarnings("ignore", message="Error parsing type annotation", category=UserWarning)

    sys.path.insert(0, str(ROOT))
    import constraints

    for name in constraints.__all__:           # load the lazy (collision) names, so that pdoc sees them
        getattr(constraints, name)
    out = Path(out)
    pdoc.render.configure(docformat="google", show_source=True, search=True,
                          footer_text="coafp — generated from the docstrings by pdoc")
    guides = sorted((HERE / "guide").glob("*.py"))
    pdoc.pdoc(*guides, *PACKAGES, output_directory=out)
    return out / "index.html"


if __name__ == "__main__":
    index = build(sys.argv[1] if len(sys.argv) > 1 else HERE / "api")
    print(f"docs: {index}")
