"""The benchmark's control laws. Each registers itself in ``bench.registry.controllers``
and is declared in the ``auv_bench.controllers`` entry-point group."""
