"""Where bnash's processes run: a private local Ray session (:mod:`~bnash.runtime.ray_session`), the
watchdog that ends it with its driver (:mod:`~bnash.runtime.ray_watchdog`), ``/proc`` readers
(:mod:`~bnash.runtime.procfs`), and what tracking needs to know of the process it runs in: which
process owns a run (:mod:`~bnash.runtime.ownership`), SIGTERM as an exception
(:mod:`~bnash.runtime.signals`) and the commit of the code (:mod:`~bnash.runtime.provenance`).
Training, evaluation, the pipeline and the launcher all start Ray through here. This file imports
nothing: the watchdog runs on the standard library alone."""
