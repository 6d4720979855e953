"""bnash's Hydra launcher plugin: multirun jobs as Ray tasks (``hydra/launcher=bnash_ray``).

Hydra imports every module under ``hydra_plugins`` at start-up, so this package stays light:
Ray is imported only when a sweep is launched.
"""
