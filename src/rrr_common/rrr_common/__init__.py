"""Shared ROS 2 plumbing of the RRR stack (docs/interfaces.md): every node builds on it.

- ``protocol`` (ROS-free): ``Ts``, joint names, load cases, owner and feedback ids, the
  /schedule logic (``Schedule``): the one home of what every package shares.
- ``cdr`` (ROS-free): the one parser of Float64MultiArray CDR bytes (raw path, recorder,
  bag analysis).
- ``topics``: topic names, message types, field layouts (the one place); re-exports
  ``protocol``'s constants.
- ``qos``: the QoS profiles, and why.
- ``msgs``: numpy <-> message packers/unpackers with validation (``MessageError``).
- ``params``: parameter specs, declaration with descriptions, validation (``ParameterError``).
- ``node``: ``run(node_factory, args)`` (the main() of every node) and the fast spin path.
- ``paths``: where a package's config files are (ament index or the package), any cwd.
- ``testing``: a PD test node (``python -m rrr_common.testing.pd_node``, not a console
  script) and an in-process recorder for tests and benchmarks.
"""
