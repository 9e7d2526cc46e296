"""
The paper's experiments and the package's own measurements, as commands (Bou Ammar, Eaton, Luna, Ruvolo,
IJCAI 2015, §7, and ``docs/``).

- ``python -m sb3_xdomain.experiments.reproduce`` (``sb3-xdomain-reproduce``): Figures 2 and 3, over seeds, in
  parallel processes, resumable (:mod:`~sb3_xdomain.experiments.reproduce`);
- ``python -m sb3_xdomain.experiments.heldout``: new tasks after the lifelong phase, at equal samples
  (:mod:`~sb3_xdomain.experiments.heldout`);
- ``python -m sb3_xdomain.experiments.acid``: cross-domain sharing on a transformed family of a domain
  (:mod:`~sb3_xdomain.experiments.acid`);
- ``python -m sb3_xdomain.experiments.novel``: each domain, and the acid families, met as a novel domain after the
  others, from an aligned start (``novel_domain_start="aligned"``) against the paper's and PG's
  (:mod:`~sb3_xdomain.experiments.novel`, ``docs/alignment.md``);
- ``python -m sb3_xdomain.experiments.stability``: the size of the knowledge base's updates as tasks accumulate
  (:mod:`~sb3_xdomain.experiments.stability`);
- ``python -m sb3_xdomain.experiments.compare``: the lifelong learners against single-task learners (defaults and
  tuned per domain) on every task of the stream at the same steps, with the limit of a linear policy
  (:mod:`~sb3_xdomain.experiments.compare`, ``docs/compare.md``);
- ``python -m sb3_xdomain.experiments.ceiling``: the limit of a linear policy on each task
  (:mod:`~sb3_xdomain.experiments.ceiling`);
- ``python -m sb3_xdomain.experiments.family_starts``: what a start built from a domain's exactly known tasks can
  promise a new task of the domain (:mod:`~sb3_xdomain.experiments.family_starts`);
- ``python -m sb3_xdomain.experiments.baselines``: the rl-zoo3 tuning behind ``hyperparams/ars.yml`` (and
  files for the other algorithms it can tune)
  (:mod:`~sb3_xdomain.experiments.baselines`);
- ``python -m sb3_xdomain.experiments.learners``: the base learners alone and inside the lifelong algorithm
  (:mod:`~sb3_xdomain.experiments.learners`);
- ``python -m sb3_xdomain.experiments.tune``: the Optuna search behind ``hyperparams/reproduce.yml``
  (:mod:`~sb3_xdomain.experiments.tune`);
- ``python -m sb3_xdomain.experiments.ablations``: the knowledge base's design choices, one at a time
  (:mod:`~sb3_xdomain.experiments.ablations`).

What the commands share (seed flags, start, cached seeds) is in :mod:`~sb3_xdomain.experiments.cli`; the
protocol itself, one seed at a time, in :mod:`~sb3_xdomain.experiments.protocol`; the statistics in
:mod:`~sb3_xdomain.experiments.results`; the figures in :mod:`~sb3_xdomain.experiments.figures`; the one evaluator
of the comparisons in :mod:`~sb3_xdomain.experiments.evaluation`.
"""
