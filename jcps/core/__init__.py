"""The numerical kernels, bottom layer: features, the linear-Gaussian policy, the REPS
dual, PUBSVE (``pubsve/``: the XLA loop, the Pallas and the native CPU solvers), the
SVR, the training-set draw, the bandit, the episode buffers. Each solver module
declares its own parameters (``PARAMS``, see ``jcps.core.params``). Nothing here
imports an environment, a method or anything above."""
