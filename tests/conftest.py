"""Order of the suite on several pytest-xdist workers: the longest modules first.

With ``--dist loadscope --no-loadscope-reorder`` (``make test``) each worker takes the next module
in collection order when it is free (xdist's default order, most tests first, hands the one-test
fuzz out last); a long module taken last runs alone at the end while the other worker idles.
Under xdist the modules of :data:`LONGEST_FIRST` are collected first, longest first; a run in one
process keeps pytest's own order.
"""

from __future__ import annotations

#: modules by their run time in the suite, longest first (``pytest --durations``): the fuzz's
#: bounds-checked children, the golden replays, the CLI's training runs, the docs' examples
LONGEST_FIRST = ("test_fuzz_configs.py", "test_golden_v0.py", "test_cli_robustness.py", "test_docs.py",
                 "test_pure_pursuit.py", "test_slam_fused.py", "test_training.py", "test_vector_env.py")


def pytest_collection_modifyitems(session, config, items):
    if not hasattr(config, "workerinput"):  # not an xdist worker
        return
    rank = {name: i for i, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: the rest keeps its order
