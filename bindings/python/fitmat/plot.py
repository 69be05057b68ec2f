"""The paper's figures with matplotlib, from what the bindings return."""
import numpy as np


def _axes(ax):
    if ax is None:
        import matplotlib.pyplot as plt

        _, ax = plt.subplots()
    return ax


def curves(reference, simulated=None, cells=None, ax=None):
    """Reference power against incidence angle for a few grid positions (paper Fig. 6),
    with a simulated set of grids (same keys) as thick lines. `cells`: (i, j) pairs."""
    ax = _axes(ax)
    n = reference["power"].shape[1]
    cells = cells or [(0, 0), (n // 2, n // 2), (n - 1, n - 1)]
    for i, j in cells:
        line, = ax.plot(reference["theta_deg"][:, i, j], reference["power"][:, i, j], lw=1, label=f"reference ({i}, {j})")
        if simulated is not None:
            ax.plot(simulated["theta_deg"][:, i, j], simulated["power"][:, i, j], lw=2.5, color=line.get_color(), alpha=0.6,
                    label=f"simulated ({i}, {j})")
    ax.set_xlabel("incidence angle (deg)")
    ax.set_ylabel("power (W)")
    ax.legend(fontsize="small")
    return ax


def error_map(reference, simulated, ax=None):
    """Mean relative error per grid position over the steps before the step limit."""
    ax = _axes(ax)
    L = reference["step_limit"]
    ref, sim = reference["power"][:L], np.nan_to_num(simulated["power"][:L])
    with np.errstate(invalid="ignore", divide="ignore"):
        mre = np.nanmean(np.abs(ref - sim) / ref, axis=0)
    im = ax.imshow(mre, origin="lower", cmap="magma")
    ax.figure.colorbar(im, ax=ax, label="mean relative error")
    ax.set_xlabel("j (along u)")
    ax.set_ylabel("i (along v)")
    return ax


def missing_map(grids, step, ax=None):
    """The missing fraction of one step's windows."""
    ax = _axes(ax)
    im = ax.imshow(grids["missing_fraction"][step], origin="lower", vmin=0, vmax=1, cmap="viridis")
    ax.figure.colorbar(im, ax=ax, label="missing fraction")
    ax.set_title(f"step {step}")
    return ax


def reward_map(report, family_index=0, ax=None):
    """A reward map of the grid search (paper Fig. 9) from fit.json, where it holds one."""
    ax = _axes(ax)
    gs = report.get("grid_search")
    if not gs or "reward" not in gs:
        raise ValueError("this fit.json holds no reward map (report_reward_*.png in the material folder has it)")
    r = np.asarray(gs["reward"][family_index], dtype=float)
    im = ax.imshow(r.T, origin="lower", aspect="auto",
                   extent=[min(gs["values"]), max(gs["values"]), min(gs["roughnesses"]), max(gs["roughnesses"])])
    ax.figure.colorbar(im, ax=ax, label="reward (1/W)")
    ax.set_xlabel("base value")
    ax.set_ylabel("base roughness")
    return ax


def findings(diagnosis, ax=None):
    """The held-out error before and after each finding of a diagnosis."""
    ax = _axes(ax)
    names = ["baseline"] + [f["effect"] for f in diagnosis["findings"]]
    values = [diagnosis["baseline"]["heldout_rmse"]] + [f["heldout_rmse_after"] for f in diagnosis["findings"]]
    ax.bar(range(len(values)), values)
    ax.set_xticks(range(len(values)), names, rotation=30, ha="right")
    ax.set_ylabel("held-out RMS (noise units)")
    return ax


def residuals(diagnosis, covariates=None, axes=None):
    """Residuals against covariates, from a diagnosis's `covariate_tests["tests"]`: per covariate,
    the final model's mean relative residual (measured / model - 1, in %) in each of the
    test's equal-count bins, drawn at the bins' middles. A covariate the diagnosis flags as
    unexplained is drawn in red. `covariates`: names to draw (default: every test);
    `axes`: one per covariate (default: a new figure). Returns the axes."""
    tests = diagnosis.get("covariate_tests", {}).get("tests", [])
    if covariates is not None:
        by_name = {t["covariate"]: t for t in tests}
        missing = [c for c in covariates if c not in by_name]
        if missing:
            raise ValueError(f"no covariate test for {', '.join(missing)}; the diagnosis has "
                             f"{', '.join(by_name) or 'none'}")
        tests = [by_name[c] for c in covariates]
    if axes is None:
        import matplotlib.pyplot as plt

        cols = min(4, max(1, len(tests)))
        rows = max(1, (len(tests) + cols - 1) // cols)
        fig, grid = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.6 * rows), squeeze=False)
        axes = list(grid.ravel())
        for ax in axes[len(tests):]:
            ax.set_visible(False)
    for t, ax in zip(tests, axes):
        mids = [0.5 * (b["lo"] + b["hi"]) for b in t["bins"]]
        pct = [100.0 * b["mean_relative_residual"] for b in t["bins"]]
        colour = "tab:red" if t.get("unexplained") else "tab:blue"
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.plot(mids, pct, "o-", color=colour)
        ax.set_xlabel(f"{t['covariate']} ({t['unit']})")
        ax.set_ylabel("measured / model - 1 (%)")
        ax.set_title(f"p = {t['p_adjusted']:.2g}, {100 * t['share']:.2g}% of variance", fontsize=9)
    return axes[: len(tests)]
