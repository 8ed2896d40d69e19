"""Experiment grids that reproduce and extend the paper's tables and figures.

The multi-seed simulator study (``reidmot study simulated --config FILE | --quick``), one job per module, each
importing only the modules listed before it:

==========================  ===========================================================================
``engine``                  tasks with dependencies, run inline, in a process pool or on Ray; content keys
``statistics``              intervals (bootstrap, Student-t), paired differences, verdicts; the metrics
``figure_config``           the ``figures:`` section (the paper's ReID figures): validation, inputs
``config``                  the study config (defaults, YAML loader, checks) and its rows
``tasks``                   what one task does: simulate, train/calibrate ReID, export crops, one cell
``plan``                    which tasks a config needs, with their keys and dependencies
``tables``                  tables (CSV/Markdown/JSON) and the README block
``figures``                 the paired-differences figure; copying figures beside a README
``paper_figures``           the paper's FPS-vs-mAP, mAP-vs-d and domain-gap figures
``simulated``               :func:`~reidmot.study.simulated.run_study`: the glue that runs all of the above
==========================  ===========================================================================

``grid``, ``paired`` and ``paper_tables`` are the single-dataset grids (``reidmot study grid | paper-table``).

Public API (stable names for scripts and benchmarks):

* configuration: :func:`reidmot.study.config.load_study_config`, :func:`reidmot.study.config.study_rows`
  (:class:`~reidmot.study.config.StudyConfig`, :class:`~reidmot.study.config.StudyRow`);
* tasks: :func:`reidmot.study.tasks.simulate_task`, :func:`reidmot.study.tasks.cell_task` (track and score one
  simulated sequence with one tracker configuration), :func:`reidmot.study.tasks.simulate_sequences`;
  :func:`reidmot.study.plan.build_study_tasks`, :func:`reidmot.study.engine.run_tasks`;
* statistics: :func:`reidmot.study.statistics.paired_bootstrap`, :func:`~reidmot.study.statistics.bootstrap_mean`,
  :func:`~reidmot.study.statistics.paired_difference` (Student-t), :func:`~reidmot.study.statistics.verdict`;
* running: :func:`reidmot.study.simulated.run_study`.
"""
