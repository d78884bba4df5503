"""The paper's experiments, regenerated (``usn-drake experiment ...``).

Orchestration only: each experiment lists its work items (one object and view,
or one trial), runs them through the cores, and turns the stored rows into
tables, tests and figures. Small modules, one job each:

- ``store``: the rows of one experiment in ``rows.jsonl`` under ``--out``, one
  line per finished item, so an interrupted run resumes where it stopped;
- ``fanout``: items in this process, in a local process pool, or on Ray;
- ``runner``: items -> fan-out -> store, with a progress bar;
- ``stats``: Wilcoxon, binomial confidence intervals, McNemar;
- ``report``: CSV, markdown tables and PNG figures;
- ``grasp_sim`` (E2, Table II), ``trials`` (E3, Table III),
  ``jaccard`` (E1, Table I), ``uncertainty`` (beyond the paper);
- ``command``: the ``experiment`` sub-command; ``checkpoint_args``: its
  ``--usn`` / ``--va`` options, which the experiments' configs read too.
"""
