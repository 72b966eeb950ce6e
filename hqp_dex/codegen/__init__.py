"""Code generation to C (CasADi's code generator): a scenario's symbolic per-tick functions as
a self-contained C library with its build files, a check against Python and a benchmark
(``hqp-dex codegen``)."""

from hqp_dex.codegen.functions import (
    LibraryFunction,
    TickState,
    library_functions,
    record_tick,
    require_grasp_scene,
    tick_inputs,
)
from hqp_dex.codegen.library import (
    CHECK_TOLERANCE,
    read_check_data,
    write_check_data,
    write_library,
)

__all__ = [
    "CHECK_TOLERANCE",
    "LibraryFunction",
    "TickState",
    "library_functions",
    "read_check_data",
    "record_tick",
    "require_grasp_scene",
    "tick_inputs",
    "write_check_data",
    "write_library",
]
