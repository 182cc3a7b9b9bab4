"""The gradient-check report: every registered check, as a table (``teac-np gradcheck``).

    python -m teac_np.checks.report

Exit status 1 if any check fails. The checks are registered in ``checks.suite`` (layers,
networks, the policy) and ``checks.loss_checks`` (the losses and the agent's chains).
"""

from __future__ import annotations

from teac_np.checks import suite
from teac_np.checks.gradcheck import format_report
from teac_np.cli_args import OneLineParser


def main(argv=None):
    """Run every registered check and print the table; exit status 1 if any fails."""
    OneLineParser(prog="python -m teac_np.checks.report",
                  description="the gradient-check report").parse_args(argv)
    results = suite.run_all(seed=0)
    print(format_report(results))
    failed = [r for r in results if not r.passed]
    print(f"\n{len(results) - len(failed)} passed, {len(failed)} failed")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
