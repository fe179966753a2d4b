"""Library entry points the ``dort`` commands, the demo and benchmarks share.

Each module joins several packages into one task: :mod:`.inference` (a checkpoint's test loop with
metrics and optional tracking), :mod:`.visualize` (pictures of samples, scenes and result files) and
:mod:`.depth_bias` (the paper's depth-bias analysis with its plot). The commands in
:mod:`dort_plugin.commands` only parse arguments and call these. Nothing is imported here, so that
importing one task does not pull in another's dependencies (OpenCV, the engine).
"""
