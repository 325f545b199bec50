"""Executors of the tabular learner: the same algorithms, run faster.

The algorithms themselves are the readable tensor code (:mod:`qirl_torch.qirl`,
:mod:`qirl_torch.configs`, :mod:`qirl_torch.baselines`, stepped by
:meth:`qirl_torch.learner.TabularLearner.step`): that is the oracle every executor here is tested
against. ``TabularLearner(backend=...)`` picks one:

| backend | module | how | agreement with the oracle |
|---|---|---|---|
| ``"fused"`` | :mod:`.fused` | the lockstep step in fewer, in-place tensor ops | bit for bit |
| ``"compiled"`` | :mod:`.fused` | the fused step under ``torch.compile`` (real-layout forms) | float rounding per step |
| ``"native"`` | :mod:`.native` + ``native_kernel.c`` | each learner's whole run in C, learner-major, on a thread pool (CPU) | float rounding per step |

:mod:`.fused_amplify` is ``amplify`` compiled for large batches. Every executor reads only what
:mod:`qirl_torch.validation` has checked; the C kernel checks its indices again.
``qirl_torch.fast``, ``qirl_torch.fast_amplify`` and ``qirl_torch.native`` are the same modules
under their earlier names.
"""
