"""Reports: results tables as Markdown (the layout of the paper's Table 2) and the helpers the
package's figures share (each feature keeps its own figures: ``reproduce``, ``explore``, ...)."""

from ._tables import results_markdown as results_markdown
from ._tables import table2_markdown as table2_markdown
from ._figures import break_at as break_at
from ._figures import legend_above as legend_above
from ._figures import stacked_axes as stacked_axes
from ._fit_files import fit_provenance as fit_provenance
from ._fit_files import fit_results as fit_results
from ._fit_files import moment_ref_length as moment_ref_length
from ._fit_files import write_fit_results as write_fit_results
from ._study_files import study_markdown as study_markdown
from ._study_files import study_provenance as study_provenance
from ._study_files import study_results as study_results
from ._study_files import write_study_results as write_study_results
