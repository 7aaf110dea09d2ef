"""The public API: the names each package re-exports (equinox's habit of listing them in a test)."""

import importlib

import pytest

TOP = {
    "AeroderivError", "__version__", "ATTAS", "Aircraft", "load_aircraft", "FlightData", "Model",
    "Scaling", "fit_scaling", "forward", "init_network", "init_stack", "predict", "predict_batch",
    "SavedModel", "load_model", "save_model", "eem", "eem_table", "coefficients_from_raw",
    "load_paper_flight", "read_attas", "read_csv", "write_csv",
}


#: loaded on first use (the module's __getattr__), so that importing the package stays quick
LAZY = {"pdm", "pdm_hessian", "pdm_seeds", "delta_method", "results_table", "check_chain_rule",
        "FitConfig", "fit_flight", "seed_keys", "StudyConfig", "TrainResult", "Status",
        "simulate_flight"}
SUBPACKAGES = {"derivs", "discover", "explore", "fitting", "flight", "neural_oem", "nn", "oem",
               "report", "reproduce", "sim", "study", "train"}


def test_lazy_top_level_names_are_the_subpackages_objects():
    import aeroderiv_jax as ad
    import aeroderiv_jax.derivs
    import aeroderiv_jax.fitting
    import aeroderiv_jax.study
    import aeroderiv_jax.train as T

    assert (LAZY | SUBPACKAGES) <= set(dir(ad))
    assert ad.pdm is aeroderiv_jax.derivs.pdm and ad.fit_flight is aeroderiv_jax.fitting.fit_flight
    assert ad.StudyConfig is aeroderiv_jax.study.StudyConfig
    # the entry points keep their subpackage's name: the package, not a function, is what
    # ``import aeroderiv_jax.train as T`` gives
    assert ad.train is T and callable(T.train) and callable(ad.study.study)
    assert callable(ad.discover.discover)
    for name in SUBPACKAGES:
        assert importlib.import_module(f"aeroderiv_jax.{name}") is getattr(ad, name)
    with pytest.raises(AttributeError):
        ad.no_such_name


@pytest.mark.slow
def test_import_does_not_load_the_heavy_subpackages():
    import subprocess
    import sys

    code = ("import sys, aeroderiv_jax; "
            "print(sorted(m for m in ('aeroderiv_jax.study', 'aeroderiv_jax.discover', "
            "'aeroderiv_jax.reproduce', 'matplotlib') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_train_names_exactly():
    import aeroderiv_jax.train as T

    assert set(T.__all__) == {
        "Algorithm", "BATCH_MODES", "BfgsConfig", "FAILED_STATUSES", "GdConfig", "GdState",
        "LbfgsConfig", "LmConfig", "METHODS", "NORMAL_END", "NcgConfig", "OK_STATUSES",
        "ProgressInfo", "RopObjective", "RunOutput", "ScgConfig", "ScgState", "Status", "TrainResult", "bfgs_run",
        "cost", "default_gtol", "gd_init", "gd_run", "gd_step", "lbfgs_run", "lm_run",
        "method_config", "ncg_run", "residuals", "scg_init", "scg_run", "scg_step",
        "status_failed", "status_message", "status_ok", "train",
    }
    assert all(hasattr(T, n) for n in T.__all__)


def test_top_level_names():
    import aeroderiv_jax as ad

    public = {n for n in dir(ad) if not n.startswith("_") or n == "__version__"}
    assert TOP <= public
    for n in TOP:
        assert getattr(ad, n) is not None


@pytest.mark.parametrize("mod, names", [
    ("aeroderiv_jax.train", ["train", "TrainResult", "Status", "status_message", "cost", "ScgConfig",
                             "ScgState", "scg_init", "scg_step", "scg_run", "gd_run", "METHODS"]),
    ("aeroderiv_jax.derivs", ["pdm", "pdm_hessian", "pdm_third", "pdm_seeds", "chain_rule_jacobian",
                              "check_chain_rule", "delta_method", "zero_method", "modified_delta_method",
                              "avg_rstd", "constants", "reconstruct", "results_table", "method_tables",
                              "derivative_rms_history", "derivative_history"]),
    ("aeroderiv_jax.nn", ["Model", "Scaling", "forward", "forward_batch", "init_network", "init_stack",
                          "activation", "activation_derivative", "scale", "unscale", "fit_scaling"]),
    ("aeroderiv_jax.flight", ["FlightData", "read_csv", "write_csv", "read_attas", "read_hfb320",
                              "coefficients_from_raw", "load_paper_flight"]),
    ("aeroderiv_jax.sim", ["simulate_flight", "simulate", "linear_model", "attas_aero", "paper_sequence"]),
    ("aeroderiv_jax.report", ["table2_markdown", "results_markdown", "fit_results", "write_fit_results",
                              "study_results", "write_study_results", "stacked_axes"]),
    ("aeroderiv_jax.reproduce", ["run_reproduction", "paper_checks", "write_reproduction",
                                 "ReproduceConfig", "twin_noise_floor", "simulated_twin"]),
    ("aeroderiv_jax.explore", ["derivative_maps", "hessian_maps", "term_consistency",
                               "derivative_envelope", "derivative_surface", "fig_terms"]),
    ("aeroderiv_jax.oem", ["oem", "OemModel", "OemResult", "oem_data", "lateral", "lateral_pr",
                           "short_period", "hfb320_longitudinal", "tc01_data", "tc04_data",
                           "output_sensitivities", "simulate_outputs"]),
    ("aeroderiv_jax.fitting", ["FitConfig", "FitResult", "fit_flight", "parse_arch",
                               "init_study_params", "seed_keys"]),
    ("aeroderiv_jax.discover", ["discover", "write_report"]),
    ("aeroderiv_jax.study", ["study", "StudyConfig", "seed_keys", "seed_mesh", "seed_statistics"]),
    ("aeroderiv_jax.neural_oem", ["neural_lateral_6dof", "output_error_cost", "simulate_all",
                                  "train_output_error", "NeuralOemConfig", "NeuralOemResult",
                                  "fit_output_error", "NeuralOemFit", "neural_oem_tables",
                                  "neural_oem_hessians", "segment_regressors", "NETWORK_INPUTS",
                                  "NETWORK_OUTPUTS", "NEURAL_OEM_METHODS",
                                  "neural_hfb320_longitudinal", "hfb320_coefficients",
                                  "fit_hfb320_output_error", "LONGITUDINAL_INPUTS",
                                  "LONGITUDINAL_OUTPUTS", "LONGITUDINAL_KEYS",
                                  "NEURAL_OEM_EQUATIONS"]),
])
def test_package_names(mod, names):
    m = importlib.import_module(mod)
    missing = [n for n in names if not hasattr(m, n)]
    assert not missing


def test_neural_oem_names_exactly():
    import aeroderiv_jax.neural_oem as NO

    assert set(NO.__all__) == {
        "NETWORK_INPUTS", "NETWORK_OUTPUTS", "NEURAL_OEM_METHODS", "NeuralOemConfig", "NeuralOemFit",
        "NeuralOemResult", "fit_output_error", "neural_lateral_6dof", "neural_oem_hessians",
        "neural_oem_tables", "output_error_cost", "segment_regressors", "simulate_all",
        "train_output_error",
        "LONGITUDINAL_INPUTS", "LONGITUDINAL_KEYS", "LONGITUDINAL_OUTPUTS", "NEURAL_OEM_EQUATIONS",
        "fit_hfb320_output_error", "hfb320_coefficients", "neural_hfb320_longitudinal",
    }
    assert all(hasattr(NO, n) for n in NO.__all__)
    for n in NO.__all__:
        assert n in NO.__doc__, n


def test_jaxopt_only_behind_its_adapter():
    """jaxopt (unmaintained) is imported by one module only."""
    from pathlib import Path

    root = Path(importlib.import_module("aeroderiv_jax").__file__).parent
    users = sorted(str(p.relative_to(root)) for p in root.rglob("*.py")
                   if "import jaxopt" in p.read_text() or "from jaxopt" in p.read_text())
    assert users == ["train/_jaxopt_adapter.py"]
