"""Where bnash's processes run: a private local Ray session (:mod:`~bnash.runtime.ray_session`), the
watchdog that ends it with its driver (:mod:`~bnash.runtime.ray_watchdog`), and ``/proc`` readers
(:mod:`~bnash.runtime.procfs`). Training, evaluation, the pipeline and the launcher all start Ray
through here. This file imports nothing: the watchdog runs on the standard library alone."""
