"""Meta-World on AVDC's protocol: a benchmark nobody here wrote (issue 18).

Meta-World (``metaworld==3.1.1``) pins MuJoCo 3.3.0; the project runs 4.0.1, on which
Meta-World's physics differ. So Meta-World lives in a virtual environment of its own
(``.venv-mw``, from ``requirements-metaworld.txt``; ``./run`` creates it) and runs as its own
process (:mod:`scenes.metaworld.worker`), which :class:`scenes.metaworld.client.MetaWorldEnv`
starts and talks to over a pipe. Nothing of Meta-World is imported into the project's process.

- :mod:`scenes.metaworld.protocol`: AVDC's tasks, cameras, seeds, step budget and scoring.
- :mod:`scenes.metaworld.worker`: the environment, its camera frames and its scripted experts.
- :mod:`scenes.metaworld.client`: the project's side.
- :mod:`sadiff_core.eval.metaworld`: ``sadiff-metaworld``, the benchmark.
"""
