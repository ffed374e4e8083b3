"""Write report/quick_verdicts.json from a quick report's verdicts.json (the CI's check).

    mpiexec -n 2 .venv/bin/sphstudy report --quick -o /tmp/rq/report --results /tmp/rq/results
    .venv/bin/python tools/quick_verdicts.py /tmp/rq/report/verdicts.json

tests/test_report.py compares the quick report computed in `make test-all` with this file,
so a change of code that flips a verdict is seen; regenerate it with the change when the
flip is meant, and say why in the commit.
"""

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(path):
    verdicts = json.loads(Path(path).read_text())
    commit = subprocess.run(["git", "rev-parse", "--short=12", "HEAD"], cwd=ROOT,
                            capture_output=True, text=True).stdout.strip()  # fmt: skip
    out = {"commit": commit, "made_by": "sphstudy report --quick (tools/quick_verdicts.py)",
           "verdicts": {v["key"]: v["verdict"] for v in verdicts}}
    (ROOT / "report" / "quick_verdicts.json").write_text(json.dumps(out, indent=1) + "\n")
    print(f"{len(out['verdicts'])} verdicts at {commit} -> report/quick_verdicts.json")


if __name__ == "__main__":
    main(sys.argv[1])
