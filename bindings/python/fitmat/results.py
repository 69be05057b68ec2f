"""Typed views of the library's JSON documents (docs/schemas): each is still the dict the
library returned, with attributes that give its parts as dataclasses."""
import dataclasses
import math


def _num(x):
    return math.nan if x is None else float(x)


@dataclasses.dataclass(frozen=True)
class Metrics:
    """The paper's metrics over the step limit: mean relative error, RMSE and MAE in W, reward = 1 / RMSE."""
    mre: float
    rmse_w: float
    mae_w: float
    reward: float
    step_limit: int

    @classmethod
    def of(cls, d):
        return cls(_num(d.get("mre")), _num(d.get("rmse_w")), _num(d.get("mae_w")), _num(d.get("reward")), int(d.get("step_limit", 0)))


@dataclasses.dataclass(frozen=True)
class Base:
    """The material's base: its BSDF family (fitmat's name), value and roughness."""
    family: str
    value: float
    roughness: float
    chosen_by: str


class FitReport(dict):
    """fit.json (fitmat-fit/1) as a dict; .base, .in_sample, .reproduces and .warnings typed."""

    @property
    def base(self):
        b = self["base"]
        return Base(b["family"], _num(b["value"]), _num(b["roughness"]), b.get("chosen_by", ""))

    @property
    def in_sample(self):
        return Metrics.of(self["metrics"]["in_sample"])

    @property
    def in_sample_uncorrected(self):
        return Metrics.of(self["metrics"]["in_sample_uncorrected"])

    @property
    def reproduces(self):
        """Whether the material reproduces its scan within the paper's 2 % (why not: self["reproduction"]["why"])."""
        return bool(self["reproduction"]["reproduces"])

    @property
    def warnings(self):
        return list(self["warnings"])


@dataclasses.dataclass(frozen=True)
class Finding:
    """An effect the diagnosis named: its parameters and their 1-sigma uncertainties, and its held-out gain."""
    effect: str
    parameters: dict
    uncertainty: dict
    gain: float
    heldout_rmse_before: float
    heldout_rmse_after: float
    meaning: str


@dataclasses.dataclass(frozen=True)
class Unexplained:
    """Structure the final model leaves along one covariate."""
    covariate: str
    share: float
    p_value: float
    moves_with: list
    description: str


class Diagnosis(dict):
    """A diagnosis (fitmat-diagnosis/1) as a dict; .findings, .unexplained and .baseline_family typed.
    d["findings"] is the raw list, d.findings the same as Finding objects."""

    @property
    def findings(self):
        return [Finding(f["effect"], dict(f["parameters"]), dict(f["uncertainty"]), _num(f["gain"]), _num(f["heldout_rmse_before"]),
                        _num(f["heldout_rmse_after"]), f["meaning"]) for f in self["findings"]]

    @property
    def unexplained(self):
        return [Unexplained(u["covariate"], _num(u["share"]), _num(u["p_value"]), list(u["moves_with"]), u["description"])
                for u in self["unexplained"]]

    @property
    def baseline_family(self):
        return self["baseline"]["family"]

    def named(self, effect):
        """The finding of `effect`, or None."""
        return next((f for f in self.findings if f.effect == effect), None)
