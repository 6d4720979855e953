"""A within-subject user study over agents, as a config: ``bnash study run|tokens|export|analyze``.

Reading order, one job per module:

- :mod:`~bnash.study.schema`: the typed schema of ``conf/study/<name>.yaml`` and of the commands'
  config, checked before anything runs;
- :mod:`~bnash.study.design`: the balanced Latin square (Williams design) and each participant's
  schedule of rounds and pages (pure functions);
- :mod:`~bnash.study.tokens`: single-use participant links and the researcher's secret (only
  hashes are kept server-side);
- :mod:`~bnash.study.store`: sessions and answers in a crash-safe append-only log, replayed on
  start; the field names a study game carries in the play split's metadata;
- :mod:`~bnash.study.server`: the web server around the games (``bnash play``'s
  :class:`~bnash.play.host.GameHost`): token links, session cookies, the pages, the researcher's
  progress page; :mod:`~bnash.study.run` checks its settings and serves it (``bnash study run``);
  :mod:`~bnash.study.client` is a participant in Python, for tests and benchmarks;
- :mod:`~bnash.study.export`: one CSV per table and a data dictionary;
- :mod:`~bnash.study.analyze`: per-condition returns and questionnaire scores, paired tests, order
  effects, figures, MLflow.

No Ray here; MLflow only through :mod:`bnash.tracking`.
"""
