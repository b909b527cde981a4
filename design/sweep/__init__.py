"""Design sweeps: thousands of robot variants through the analyses, batched, resumable, on joblib or Dask."""

from .spec import (SweepSpec, Parameter, Sampling, Analyses, LinearAnalysis, CertifyAnalysis, Table2Analysis,
                   ZmpAnalysis, Variant, load_sweep, sweep_from_dict, set_key, variant_robot, example_sweep_toml)
from .batch_loops import (ArmTerms, BatchLoops, batched_interconnect, batch_loops, motion_response)
from .margins import (batch_margins, GRID_POINTS, W_MIN, W_MAX, COND_MAX)
from .linear import (linear_rows, frequency_label)
from .store import (SweepStore, SWEEP_MARKER, result_table, StoreError)
from .run import (run_batch, run_sweep, SweepRun, batches)

__all__ = ['SweepSpec', 'Parameter', 'Sampling', 'Analyses', 'LinearAnalysis', 'CertifyAnalysis', 'Table2Analysis',
           'ZmpAnalysis', 'Variant', 'load_sweep', 'sweep_from_dict', 'set_key', 'variant_robot', 'example_sweep_toml',
           'ArmTerms', 'BatchLoops', 'batched_interconnect', 'batch_loops', 'motion_response',
           'batch_margins', 'GRID_POINTS', 'W_MIN', 'W_MAX', 'COND_MAX',
           'linear_rows', 'frequency_label',
           'SweepStore', 'SWEEP_MARKER', 'result_table', 'StoreError',
           'run_batch', 'run_sweep', 'SweepRun', 'batches']
