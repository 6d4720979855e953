"""A within-subject user study over agents, as a config: ``bnash study tokens|export|analyze``
(``bnash study run``, the web server, is built on these modules).

Reading order, one job per module:

- :mod:`~bnash.study.schema`: the typed schema of ``conf/study/<name>.yaml`` and of the commands'
  config, checked before anything runs;
- :mod:`~bnash.study.design`: the balanced Latin square (Williams design) and each participant's
  schedule of rounds and pages (pure functions);
- :mod:`~bnash.study.tokens`: single-use participant links and the researcher's secret (only
  hashes are kept server-side);
- :mod:`~bnash.study.store`: sessions and answers in a crash-safe append-only log, replayed on
  start; the field names a study game carries in the play split's metadata;
- :mod:`~bnash.study.export`: one CSV per table and a data dictionary;
- :mod:`~bnash.study.analyze`: per-condition returns and questionnaire scores, paired tests, order
  effects, figures, MLflow.

No Ray here; MLflow only through :mod:`bnash.tracking`.
"""
