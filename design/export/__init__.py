"""Deployment: the sampled controller as dependency-free C99, and the compiled C in the loop."""

from .parameters import (BAKED, ControllerExport, ExportMismatch, controller_export, robot_fingerprint)
from .software_in_loop import (STRICT_FLAGS, CompiledController, ExportError, compile_export, run_in_loop)
from .zmp_export import (OSQP_FLAGS, ZMP_STATUS, export_filter, zmp_filter_sources)
from .zmp_in_loop import (ZMP_FLAGS, CompiledZmpFilter, compile_zmp_filter)
from .c_export import (EXPORT_FORMAT, MEASUREMENT_DOCS, PARAMETER_DOCS, export_metadata, export_sources,
                       generated_step_c)

__all__ = ["BAKED", "ControllerExport", "ExportMismatch", "controller_export", "robot_fingerprint",
           "EXPORT_FORMAT", "MEASUREMENT_DOCS", "PARAMETER_DOCS", "export_metadata", "export_sources", "generated_step_c",
           "STRICT_FLAGS", "CompiledController", "ExportError", "compile_export", "run_in_loop",
           "OSQP_FLAGS", "ZMP_STATUS", "export_filter", "zmp_filter_sources",
           "ZMP_FLAGS", "CompiledZmpFilter", "compile_zmp_filter"]
