"""What the report sets beside our results: the paper's Table I (`paper_results.csv`: GAIL-PPO,
5 expert trajectories), and on each task the normalized return of a policy that always outputs
zeros (`zero_action_normalized_return` in the task's expert metadata).
"""

import csv
from functools import cache
from pathlib import Path

from ail.demonstrations import DemonstrationError, folder_for, read_metadata
from ail.report.runs import CellKey, Run, env_name_of

PAPER_RESULTS = Path(__file__).with_name("paper_results.csv")
PAPER_ALGO, PAPER_EXPERTS = "gail_ppo", 5  # the setting of the paper's Table I
ZERO_ACTION = "zero_action_normalized_return"


@cache
def read_paper_results() -> dict[tuple[str, str], float]:
    """The paper's Table I, {(reward, env): normalized return} (printed with 3 decimals)."""
    with open(PAPER_RESULTS, newline="") as f:
        rows = csv.DictReader(line for line in f if not line.startswith("#"))
        return {(row["reward"], row["env"]): float(row["normalized_return"]) for row in rows}


def paper_value(key: CellKey) -> float | None:
    """The paper's Table I value of a cell in the paper's setting; None for any other cell."""
    if (key.algo, key.experts) != (PAPER_ALGO, PAPER_EXPERTS):
        return None
    return read_paper_results().get((key.reward, key.env_name))


def at_table_budget(key: CellKey) -> bool:
    """Whether the cell's runs trained their task's Table I budget, so that the paper's value
    (of runs that ended learning) compares with them: a short look does not."""
    return key.table_budget is None or key.total_steps == key.table_budget


def zero_action_scores(runs: list[Run], task: str) -> list[float]:
    """The zero-action normalized return of a task (a CellKey's env), from the expert metadata
    the runs of its env used (`<demonstrations.root>/<env>`, or experts/<env>; experts/ without
    runs): one value per distinct one found, none where no metadata has it."""
    env = env_name_of(task)
    roots = {run.demonstrations_root for run in runs if run.env == env} or {None}
    scores = set()
    for root in roots:
        try:
            value = read_metadata(folder_for(env, root)).get(ZERO_ACTION)
        except DemonstrationError:
            continue
        if value is not None:
            scores.add(float(value))
    return sorted(scores)
