"""Flight data: the FlightData record, readers and writers (ATTAS, HFB-320, SIDPAC .mat), filters,
coefficients from sensors."""

from ._coefficients import accel_to_cg as accel_to_cg
from ._coefficients import coefficients_from_raw as coefficients_from_raw
from ._coefficients import flow_to_cg as flow_to_cg
from ._coefficients import rigid_body_moments as rigid_body_moments
from ._csv import read_csv as read_csv
from ._csv import read_sidecar as read_sidecar
from ._csv import sidecar_path as sidecar_path
from ._csv import write_csv as write_csv
from ._csv import write_sidecar as write_sidecar
from ._filters import DIFF8_COEFFS as DIFF8_COEFFS
from ._filters import SPENCER_5 as SPENCER_5
from ._filters import SPENCER_15 as SPENCER_15
from ._filters import derivative as derivative
from ._filters import differentiate as differentiate
from ._filters import savgol_differentiate as savgol_differentiate
from ._filters import savgol_smooth as savgol_smooth
from ._filters import smooth as smooth
from ._filters import spencer_smooth as spencer_smooth
from ._paper import load_paper_flight as load_paper_flight
from ._readers import ATTAS_BIASES as ATTAS_BIASES
from ._readers import ATTAS_CHANNELS as ATTAS_CHANNELS
from ._readers import HFB320_CHANNELS as HFB320_CHANNELS
from ._readers import PAPER_FILES as PAPER_FILES
from ._readers import attas_dir as attas_dir
from ._readers import read_attas as read_attas
from ._readers import read_hfb320 as read_hfb320
from ._readers import read_matrix as read_matrix
from ._sidpac import SIDPAC_CHANNELS as SIDPAC_CHANNELS
from ._sidpac import read_sidpac as read_sidpac
from ._sidpac import smoothed_first_value as smoothed_first_value
from ._record import RAW_CHANNELS as RAW_CHANNELS
from ._record import VOCABULARY as VOCABULARY
from ._record import FlightData as FlightData
from ._record import segments_from_time as segments_from_time
