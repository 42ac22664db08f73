"""
Research probes: one-off measurements behind a paragraph of the docs (why d9 stalls on Hopper, what the critic
sees over the integers, what a step costs, the identity tasks, ...). Each is ``python -m benchmarks.probes.<name>``,
prints a table and writes its result files; they import the runner (:mod:`benchmarks.runner`) and the library,
never each other or the command-line tools.
"""
