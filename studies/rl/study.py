#!/usr/bin/env python3
"""Why the paper's TD3 agent failed (section 4.3, Table 1, Figs. 7-9): the agent rerun on
fitmat's environment, one change at a time, and the fixed agent on held-out materials
against grid search, Nelder-Mead and CMA-ES.

    studies/rl/study.py OUT_DIR [--steps 6000] [--seeds 3] [--grid 2] [--jobs 2] [--fixed A,B] [--quick]
    studies/rl/study.py OUT_DIR --from OUT_DIR/rl.json      (tables and figures only)

Writes OUT_DIR/rl.json (every run's numbers), OUT_DIR/episodes.json.gz (every training
episode's actions and rewards), the figures OUT_DIR/*.png, and, unless
--quick, the tables between `<!-- rl -->` and `<!-- end rl -->` in docs/rl.md. Needs the
packages of `pip install -e bindings/python[rl-study]` (studies/rl/run.sh installs them).
The references are fitmat synth scans (seed 1) of library materials and of real measured
retro-reflection shapes; the rewards are the paper's, under the paper's u8 encoding.
"""
import argparse
import concurrent.futures
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
import common  # noqa: E402

TRAIN = ["astroquartz", "white_paint", "black_paint", "silica_black", "kapton", "honeycomb", "brushed_aluminium", "cfrp",
         "measured:merl/orange-paint", "measured:merl/pvc", "measured:nielsen/cardboard", "measured:rgl-isotropic/cm_white_rgb"]
HELD_OUT = ["mli_foil", "kapton_netting", "solar_cell", "measured:merl/pink-fabric2", "measured:merl/polyethylene",
            "measured:rgl-isotropic/paper_red_rgb", "measured:nielsen/yellowpaper"]

# One change at a time from the paper's TD3 #2 (the faster network; TD3 #1 is run as the
# paper ran it too). env: BaseChoiceEnv options; agent: PaperTD3 settings; grid: the grids'
# size instead of --grid.
CONDITIONS = {
    "paper_td3_1": {"network": "td3_1"},
    "paper_td3_2": {},
    "reward_relative": {"env": {"reward_scale": "relative"}},
    "reward_negative_relative": {"env": {"reward_scale": "negative_relative"}},
    "loss_mse": {"agent": {"loss": "mse"}},
    "replay_100k_batch_256": {"agent": {"buffer_size": 100000, "batch_size": 256}},
    "gamma_0": {"agent": {"gamma": 0.0}},
    "family_fixed_diffuse": {"env": {"family": "diffuse"}},
    "observation_relative": {"env": {"observation_scale": "relative"}},
    "no_simulated_grids": {"env": {"observe_simulated": False}},
    "grid_4x4": {"grid": 4},
    "grid_16x16": {"grid": 16},
}


def make_scans(fitmat_bin, work, names):
    paths = []
    for name in names:
        d = os.path.join(work, name.replace("/", "_").replace(":", "_"))
        if not os.path.isdir(d):
            subprocess.run([fitmat_bin, "synth", d, "--material", name, "--seed", "1"], capture_output=True, text=True, check=True)
        paths.append(d)
    return paths


class World:
    """The reference scans as BaseProblems, with each one's grid-search reward map."""

    def __init__(self, paths, names, grid):
        import fitmat
        self.names = names
        self.context = fitmat.Context("cpu")
        self.problems = [fitmat.BaseProblem(fitmat.Dataset(p, self.context), grid=grid, encoding="u8") for p in paths]
        from fitmat.rl import BaseChoiceEnv
        env = BaseChoiceEnv(self.problems)
        self.maps, self.values, self.roughnesses = [], None, None
        for i in range(len(self.problems)):
            m, self.values, self.roughnesses = env.reward_map(i)
            self.maps.append(m)
        self.best = [float(m.max()) for m in self.maps]
        # A uniform random base's mean reward, as a share of the grid search's best.
        self.random_share = [float(m.mean() / b) for m, b in zip(self.maps, self.best)]

    def shares(self):
        """[material][family][value][roughness]: each base's reward over the material's best."""
        return np.stack([m / b for m, b in zip(self.maps, self.best)])

    def best_constant(self):
        """The one base that scores best on all these materials together (mean share), as
        (family, value index, roughness index), and that mean share."""
        mean = self.shares().mean(0)
        f, i, j = np.unravel_index(mean.argmax(), mean.shape)
        return (int(f), int(i), int(j)), float(mean.max())


class Recorder:
    """Wraps the environment and keeps, per episode, the material, the start and every
    action with its reward as a share of that material's grid-search best."""

    def __init__(self, env, best):
        import gymnasium

        class Wrapped(gymnasium.Wrapper):
            def reset(w, **kw):
                obs, info = w.env.reset(**kw)
                self.episodes.append({"material": info["material"], "start": self._share(info), "actions": [], "shares": []})
                return obs, info

            def step(w, action):
                obs, r, term, trunc, info = w.env.step(action)
                e = self.episodes[-1]
                e["actions"].append([info["glossy"], info["value"], info["roughness"]])
                e["shares"].append(self._share(info))
                return obs, r, term, trunc, info

        self.best = best
        self.episodes = []
        self.env = Wrapped(env)

    def _share(self, info):
        return info["reward_w"] / self.best[info["material"]]


def evaluate_policy(model, env, best, starts=5, seed=1000):
    """The trained policy, deterministic, from `starts` random bases on every material:
    per material the share of the grid-search best after the first action and after 10."""
    rng = np.random.default_rng(seed)
    out = []
    for m in range(len(env.problems)):
        first, last = [], []
        for _ in range(starts):
            obs, _ = env.reset(options={"material": m, "action": rng.uniform(0, 1, 3)})
            for k in range(env.episode_length):
                action, _ = model.predict(obs, deterministic=True)
                obs, _, _, _, info = env.step(action)
                share = info["reward_w"] / best[m]
                if k == 0:
                    first.append(share)
            last.append(share)
        out.append({"first": float(np.mean(first)), "last": float(np.mean(last))})
    return out


def train_one(job):
    """One training run: (condition, seed, steps, grid, training scans, held-out scans),
    evaluated on both. Runs in its own process, one thread."""
    import torch
    torch.set_num_threads(1)
    from agent import PaperTD3
    from fitmat.rl import BaseChoiceEnv
    cond, seed, steps, grid, paths, held_paths = job
    spec = CONDITIONS[cond]
    world = World(paths, TRAIN, spec.get("grid", grid))
    env = BaseChoiceEnv(world.problems, **spec.get("env", {}))
    rec = Recorder(env, world.best)
    rec.env.reset(seed=seed)
    t0 = time.time()
    model = PaperTD3(rec.env, network=spec.get("network", "td3_2"), seed=seed, **spec.get("agent", {}))
    model.learn(total_timesteps=steps)
    seconds = time.time() - t0
    eval_env = BaseChoiceEnv(world.problems, **spec.get("env", {}))
    ev = evaluate_policy(model, eval_env, world.best)
    # The materials it never saw: the paper's aim, parameters for a new sample without a search.
    held = World(held_paths, HELD_OUT, spec.get("grid", grid))
    t0 = time.time()
    hev = evaluate_policy(model, BaseChoiceEnv(held.problems, **spec.get("env", {})), held.best)
    held_seconds = (time.time() - t0) / (5 * len(held.problems))
    # After the replay buffer's random phase: episodes whose actions the agent chose.
    learned = [e for e in rec.episodes if len(e["shares"]) == env.episode_length][model.learning_starts // env.episode_length:]
    tail = learned[-100:]
    sat = model.collect_saturation[-1000:]
    return {
        "condition": cond, "seed": seed, "steps": steps, "seconds": seconds,
        "episodes": [{"material": e["material"], "start": e["start"], "shares": e["shares"], "actions": e["actions"]}
                     for e in rec.episodes],
        "eval": ev,
        "eval_first_mean": float(np.mean([x["first"] for x in ev])),
        "eval_last_mean": float(np.mean([x["last"] for x in ev])),
        "held_out": dict(zip(HELD_OUT, hev)),
        "held_out_first_mean": float(np.mean([x["first"] for x in hev])),
        "held_out_last_mean": float(np.mean([x["last"] for x in hev])),
        "held_out_seconds_per_episode": held_seconds,
        "tail_mean_share": float(np.mean([np.mean(e["shares"]) for e in tail])) if tail else None,
        "tail_worse_than_start": float(np.mean([e["shares"][-1] < e["start"] for e in tail])) if tail else None,
        "saturated_outputs": float(np.mean(sat)) if sat else None,
        "glossy_share": float(np.mean([a[0] for e in tail for a in e["actions"]])) if tail else None,
        "td_beyond_delta": float(np.mean(model.td_beyond_delta[-1000:])) if model.td_beyond_delta else None,
        "td_target_scale": float(np.mean(model.td_target_scale[-1000:])) if model.td_target_scale else None,
    }


def searches(world, index, predicted=None):
    """Grid search, Nelder-Mead (NLopt, per family from the centre) and CMA-ES (cma, per
    family) on one material: simulations to reach 99 % of the grid search's best reward,
    the share reached, and wall time. With `predicted` (glossy, value, roughness, seconds
    to predict): that base alone, and Nelder-Mead in its family from it."""
    import cma
    import nlopt
    p, best = world.problems[index], world.best[index]
    out = {}
    t0 = time.time()
    v = np.linspace(1.0 / 64, 1.0, 64)
    r = np.linspace(0.0, 1.0, 64)
    vv, rr = np.meshgrid(v, r, indexing="ij")
    grid_best = max(float(p.evaluate(g, vv, rr).max()) for g in (0, 1))
    out["grid"] = {"simulations": 2 * 64 * 64, "share": grid_best / best, "seconds": time.time() - t0}

    def run(minimise_family, families=(0, 1), start=(0.5, 0.5), extra_seconds=0.0):
        count, reached, top = 0, None, 0.0
        t = time.time()
        for glossy in families:
            def f(x, *_):
                nonlocal count, reached, top
                count += 1
                w = float(p.evaluate(glossy, float(np.clip(x[0], 0, 1)), float(np.clip(x[1], 0, 1))))
                top = max(top, w / best)
                if reached is None and top >= 0.99:
                    reached = count
                return w
            minimise_family(f, start)
        return {"simulations": count, "to_99": reached, "share": top, "seconds": time.time() - t + extra_seconds}

    def nelder_mead(f, start):
        o = nlopt.opt(nlopt.LN_NELDERMEAD, 2)
        o.set_lower_bounds([0, 0])
        o.set_upper_bounds([1, 1])
        o.set_max_objective(lambda x, grad: f(x))
        o.set_maxeval(200)
        o.set_xtol_rel(1e-4)
        o.optimize(list(start))

    def cmaes(f, start):
        es = cma.CMAEvolutionStrategy(list(start), 0.3, {"bounds": [0, 1], "maxfevals": 200, "seed": 1, "verbose": -9})
        while not es.stop():
            xs = es.ask()
            es.tell(xs, [-f(x) for x in xs])

    out["neldermead"] = run(nelder_mead)
    out["cmaes"] = run(cmaes)
    if predicted is not None:
        glossy, value, roughness, seconds = predicted
        out["direct"] = run(lambda f, start: f(start), (glossy,), (value, roughness), seconds)
        out["direct_then_neldermead"] = run(nelder_mead, (glossy,), (value, roughness), seconds)
    return out


def all_materials(binary):
    listing = subprocess.run([binary, "synth", "--list"], capture_output=True, text=True, check=True).stdout
    names = []
    for line in listing.splitlines():
        word = line.strip().split(":")[0] if not line.strip().startswith("measured:") else line.strip()
        if line.startswith("    ") and word and " " not in word and not word.startswith("panel_"):
            names.append(word)
    return names


def features(problem):
    """A scan's reference grids as a network's input: log10 of the power (W), a floor of
    1e-12 W where a grid has no value."""
    return np.log10(np.maximum(np.nan_to_num(problem.reference, nan=0.0), 1e-12)).ravel().astype(np.float32)


def direct_model(binary, work, grid, seeds):
    """What the paper wanted without reinforcement learning: a network that maps a scan's
    reference grids to its base in one step, trained by regression on the grid search's
    best base of fitmat synth scans (every library material and measured shape but the
    held-out ones and the calibration panels, `seeds` each)."""
    import torch
    torch.manual_seed(1)
    names = [n for n in all_materials(binary) if n not in HELD_OUT]
    import fitmat
    context = fitmat.Context("cpu")
    xs, ys = [], []
    for seed in seeds:
        for n in names:
            d = os.path.join(work, f"direct_{seed}_" + n.replace("/", "_").replace(":", "_"))
            if not os.path.isdir(d):
                subprocess.run([binary, "synth", d, "--material", n, "--seed", str(seed)], capture_output=True, text=True, check=True)
            p = fitmat.BaseProblem(fitmat.Dataset(d, context), grid=grid, encoding="u8")
            v = np.linspace(1.0 / 64, 1.0, 64)
            r = np.linspace(0.0, 1.0, 64)
            vv, rr = np.meshgrid(v, r, indexing="ij")
            maps = np.stack([p.evaluate(g, vv, rr) for g in (0, 1)])
            f, i, j = np.unravel_index(maps.argmax(), maps.shape)
            xs.append(features(p))
            ys.append([f, v[i], r[j]])
    x = torch.tensor(np.array(xs))
    y = torch.tensor(np.array(ys, dtype=np.float32))
    mean, std = x.mean(0), x.std(0) + 1e-6
    net = torch.nn.Sequential(torch.nn.Linear(x.shape[1], 64), torch.nn.ReLU(), torch.nn.Linear(64, 64), torch.nn.ReLU(),
                              torch.nn.Linear(64, 3))
    opt = torch.optim.Adam(net.parameters(), lr=1e-3, weight_decay=1e-4)
    for _ in range(3000):
        out = net((x - mean) / std)
        loss = torch.nn.functional.binary_cross_entropy_with_logits(out[:, 0], y[:, 0]) + \
            torch.nn.functional.mse_loss(torch.sigmoid(out[:, 1:]), y[:, 1:])
        opt.zero_grad()
        loss.backward()
        opt.step()

    def predict(problem):
        t = time.time()
        with torch.no_grad():
            o = net((torch.tensor(features(problem))[None] - mean) / std)[0]
        return int(o[0] > 0), float(torch.sigmoid(o[1])), float(torch.sigmoid(o[2])), time.time() - t

    return predict, {"scans": len(xs), "materials": len(names), "seeds": list(seeds), "final_loss": loss.item()}


def figures(doc, world, out):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    runs = doc["runs"]
    # Fig. 7 of the paper: each line an episode's shares over its steps (0: the random start).
    for cond in ("paper_td3_2", "paper_td3_1", "fixed"):
        rs = [x for x in runs if x["condition"] == cond and x["seed"] == 1]
        if not rs:
            continue
        eps = [e for e in rs[0]["episodes"] if len(e["shares"]) == 10]
        fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 4))
        cmap = plt.get_cmap("viridis")
        random_phase = CONDITIONS.get(cond, {}).get("agent", {}).get("learning_starts", 200) // 10
        for k, e in enumerate(eps):
            colour = "lightblue" if k < random_phase else cmap(k / len(eps))
            ax.plot(range(11), [e["start"]] + e["shares"], color=colour, lw=0.4, alpha=0.4)
        ax.set_xlabel("step in episode (0: random start)")
        ax.set_ylabel("reward / grid search's best")
        ax.set_title("each line an episode, coloured by number (light blue: random phase)", fontsize=9)
        k = np.arange(len(eps))
        bx.plot(k, [np.mean(e["shares"]) for e in eps], ".", ms=2, color="C0", label="mean of the episode's 10 actions")
        bx.plot(k, [e["start"] for e in eps], ".", ms=2, color="grey", alpha=0.5, label="its random start")
        w = 25
        if len(eps) > w:
            roll = np.convolve([np.mean(e["shares"]) for e in eps], np.ones(w) / w, mode="valid")
            bx.plot(k[w - 1:], roll, color="C1", label=f"mean of {w} episodes")
        bx.axvline(random_phase, color="lightblue")
        bx.set_xlabel("episode")
        bx.set_ylim(0, 1.05)
        bx.legend(fontsize=8)
        fig.suptitle(f"{cond}, seed 1 (the paper's Fig. 7)")
        fig.tight_layout()
        fig.savefig(os.path.join(out, f"episodes_{cond}.png"), dpi=110)
        plt.close(fig)
    # Figs. 8-9: the chosen (value, roughness) over astroquartz's reward map.
    aq = world.names.index("astroquartz")
    for cond in ("paper_td3_2", "fixed"):
        rs = [x for x in runs if x["condition"] == cond and x["seed"] == 1]
        if not rs:
            continue
        # As the paper's Fig. 8: ten of its episodes from the 100th on, and its last ten.
        numbered = [(k, e) for k, e in enumerate(rs[0]["episodes"]) if e["material"] == aq and len(e["actions"]) == 10]
        early = [e for k, e in numbered if k >= 100][:10]
        late = [e for _, e in numbered[-10:]]
        fig, axes = plt.subplots(1, 2, figsize=(10, 4))
        for fam, ax in enumerate(axes):
            m = world.maps[aq][fam] / world.best[aq]
            im = ax.imshow(np.maximum(m, 1e-3), origin="lower", extent=[0, 1, world.values[0], 1], aspect="auto",
                           norm=matplotlib.colors.LogNorm(1e-3, 1), cmap="magma")
            for part, colour in ((early, "cyan"), (late, "lime")):
                pts = [a for e in part for a in e["actions"] if a[0] == fam]
                if pts:
                    ax.scatter([a[2] for a in pts], [a[1] for a in pts], s=8, color=colour)
            ax.set_title(("diffuse" if fam == 0 else "glossy") + " base: reward / best (log)")
            ax.set_xlabel("base_roughness")
            ax.set_ylabel("base_value")
        fig.colorbar(im, ax=axes)
        fig.suptitle(f"{cond}, seed 1, astroquartz: actions taken (with exploration) in 10 of its episodes from the 100th "
                     "(cyan) and its last 10 (green)", fontsize=9)
        fig.savefig(os.path.join(out, f"actions_{cond}.png"), dpi=110)
        plt.close(fig)
    # The ablation: each condition's evaluated share per seed.
    conds = [c for c in dict.fromkeys(list(CHANGES) + ["fixed"]) if any(x["condition"] == c for x in runs)]
    fig, ax = plt.subplots(figsize=(8, 4))
    for i, c in enumerate(conds):
        ys = [x["eval_first_mean"] for x in runs if x["condition"] == c]
        hs = [x["held_out_first_mean"] for x in runs if x["condition"] == c and "held_out_first_mean" in x]
        ax.scatter([i - 0.1] * len(ys), ys, color="k", s=12, label="training materials" if i == 0 else None)
        ax.plot([i - 0.35, i + 0.05], [np.mean(ys)] * 2, color="k")
        if hs:
            ax.scatter([i + 0.1] * len(hs), hs, color="C1", s=12, label="held-out materials" if i == 0 else None)
            ax.plot([i - 0.05, i + 0.35], [np.mean(hs)] * 2, color="C1")
    ax.axhline(np.mean(world.random_share), color="grey", ls="--", label="a random base")
    ax.set_xticks(range(len(conds)), conds, rotation=30, ha="right")
    ax.set_ylabel("reward / grid search's best")
    ax.set_ylim(0, 1.05)
    ax.legend()
    ax.set_title("trained policy's first action from random starts, per seed")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "ablation.png"), dpi=110)
    plt.close(fig)


def summarise(runs):
    s = {}
    for c in sorted({x["condition"] for x in runs}):
        rs = [x for x in runs if x["condition"] == c]
        s[c] = {k: {"mean": float(np.mean([x[k] for x in rs])), "min": float(np.min([x[k] for x in rs])),
                    "max": float(np.max([x[k] for x in rs]))}
                for k in ("eval_first_mean", "eval_last_mean", "tail_mean_share", "tail_worse_than_start", "saturated_outputs",
                          "held_out_first_mean", "held_out_last_mean", "glossy_share", "td_beyond_delta", "td_target_scale", "seconds")}
        s[c]["seeds"] = len(rs)
    return s


DOC = os.path.join(common.ROOT, "docs", "rl.md")
BEGIN, END = "<!-- rl -->", "<!-- end rl -->"
CHANGES = {
    "paper_td3_1": "none: Table 1's TD3 #1",
    "paper_td3_2": "none: Table 1's TD3 #2",
    "reward_relative": "reward times the reference's mean power (1 / relative RMSE)",
    "reward_negative_relative": "reward minus the relative RMSE (bounded by 0)",
    "loss_mse": "critic loss squared error instead of Huber",
    "replay_100k_batch_256": "replay buffer 100,000, batch 256",
    "gamma_0": "discount 0 (a contextual bandit)",
    "family_fixed_diffuse": "no rounded boolean: diffuse always",
    "observation_relative": "grids divided by the reference's mean power",
    "no_simulated_grids": "observation the reference alone",
    "grid_4x4": "grids 4 x 4 instead of 2 x 2",
    "grid_16x16": "grids 16 x 16 instead of 2 x 2",
}


def span(summary, key, digits=2):
    x = summary[key]
    if x["mean"] is None:
        return "–"
    return f"{x['mean']:.{digits}f} [{x['min']:.{digits}f}, {x['max']:.{digits}f}]"


def baselines(world, held):
    """A base chosen without looking at the scan: uniform random, and the one base best on
    all training materials together (also scored on the held-out ones)."""
    (f, i, j), train = world.best_constant()
    return {"random_share_mean": float(np.mean(world.random_share)),
            "constant_base": {"glossy": f, "value": float(world.values[i]), "roughness": float(world.roughnesses[j]),
                              "train_share": train, "held_out_share": float(held.shares()[:, f, i, j].mean())}}


def modal_actions(doc, condition):
    """Per seed: the most frequent action of the last 100 training episodes, and its share."""
    import collections
    out = []
    for r in doc["runs"]:
        if r["condition"] != condition:
            continue
        acts = [(bool(a[0]), round(a[1], 2), round(a[2], 2)) for e in r["episodes"][-100:] for a in e["actions"]]
        (g, v, ro), n = collections.Counter(acts).most_common(1)[0]
        out.append(f"seed {r['seed']}: {'glossy' if g else 'diffuse'}, value {v:.2f}, roughness {ro:.2f} ({n / len(acts):.0%})")
    return "; ".join(out)


def doc_block(doc):
    s = doc["summary"]
    random_share = doc["baselines"]["random_share_mean"]
    cb = doc["baselines"]["constant_base"]
    lines = [f"Machine: {doc['machine']}. Commit {doc['commit']}, `{doc['command']}`: {doc['steps']} environment steps "
             f"({doc['steps'] // 10} episodes) per run, grids {doc['grid']} x {doc['grid']} unless the row says otherwise, "
             f"the u8 encoding, {len(doc['train'])} training and {len(doc['held_out'])} held-out materials (fitmat synth "
             "scans, seed 1, of library materials and of real measured retro-reflection shapes).", "",
             "Shares are of the grid search's best reward on each material (1: the grid search's base), mean over the "
             f"materials and five random starts. A uniform random base scores {random_share:.2f}; the one base best on "
             f"all training materials together ({'glossy' if cb['glossy'] else 'diffuse'}, value {cb['value']:.2f}, roughness "
             f"{cb['roughness']:.2f}) scores {cb['train_share']:.2f} on them and {cb['held_out_share']:.2f} on the held-out "
             "ones. Each cell: mean over seeds [lowest, highest].", "",
             "| condition | changed from the paper | seeds | first action, training materials | first action, held-out "
             "| last 100 episodes: final action worse than the random start | policy outputs at a bound "
             "| TD errors past Huber's delta | mean TD target |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for c in list(CHANGES) + ["fixed"]:
        if c not in s:
            continue
        what = CHANGES.get(c) or ("all of: " + ", ".join(CHANGES[x] for x in doc["fixed"]))
        lines.append(f"| {c} | {what} | {s[c]['seeds']} | {span(s[c], 'eval_first_mean')} | {span(s[c], 'held_out_first_mean')} "
                     f"| {span(s[c], 'tail_worse_than_start')} | {span(s[c], 'saturated_outputs')} "
                     f"| {span(s[c], 'td_beyond_delta')} | {span(s[c], 'td_target_scale', 3 if s[c]['td_target_scale']['mean'] < 100 else 0)} |")
    lines += ["", "The most frequent action of the last 100 training episodes, and the share of the actions exactly "
              "there (epsilon-greedy and the exploration noise spread the others):", ""]
    for c in ("paper_td3_1", "paper_td3_2", "reward_relative", "reward_negative_relative", "fixed"):
        if c in s:
            lines.append(f"- {c}: {modal_actions(doc, c)}")
    lines += ["", "Held-out materials: simulations to reach 99 % of the grid search's best reward (– : never), the best share "
              "reached, and wall time. Nelder-Mead (NLopt) and CMA-ES (cma) run per family from the centre, 200 "
              "simulations each at most. The direct network maps the reference grids to a base in one step (trained on "
              f"{doc['direct_model']['scans']} synth scans of {doc['direct_model']['materials']} other materials); Nelder-Mead "
              "then polishes its base in its family.", ""]
    fixed = [r for r in doc["runs"] if r["condition"] == "fixed"]
    head = ("| material | grid search | Nelder-Mead | CMA-ES | direct network (1 simulation) | direct network, then Nelder-Mead |"
            + (" fixed agent, first action (2 simulations): share, time per action |" if fixed else ""))
    lines += [head, "| --- | --- | --- | --- | --- | --- |" + (" --- |" if fixed else "")]
    for m, r in doc["searches"].items():
        cells = [f"{r['grid']['simulations']} sims, {r['grid']['seconds']:.2f} s"]
        for k in ("neldermead", "cmaes", "direct", "direct_then_neldermead"):
            x = r[k]
            cells.append(f"{x['to_99'] if x['to_99'] is not None else '–'} of {x['simulations']} sims, "
                         f"{x['share']:.3f}, {x['seconds']:.3f} s")
        if fixed:
            shares = [f["held_out"][m]["first"] for f in fixed]
            secs = np.mean([f["held_out_seconds_per_episode"] for f in fixed]) / 10
            cells.append(f"{np.mean(shares):.3f} [{min(shares):.3f}, {max(shares):.3f}], {secs * 1000:.1f} ms")
        lines.append(f"| {m} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def save(doc, folder):
    """rl.json without the episodes, and the episodes (rounded to 4 digits) gzipped beside it
    in episodes.json.gz, keyed as the runs: the per-episode record is most of the data."""
    import gzip
    def r4(x):
        return round(x, 4) if isinstance(x, float) else x
    episodes = [[{"material": e["material"], "start": r4(e["start"]), "shares": [r4(x) for x in e["shares"]],
                  "actions": [[a[0]] + [r4(x) for x in a[1:]] for a in e["actions"]]} for e in run["episodes"]]
                for run in doc["runs"]]
    light = dict(doc, runs=[{k: v for k, v in run.items() if k != "episodes"} for run in doc["runs"]])
    common.write_json(os.path.join(folder, "rl.json"), light)
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".study.")
    with os.fdopen(fd, "wb") as f:
        f.write(gzip.compress(json.dumps(episodes, separators=(",", ":")).encode()))
    os.replace(tmp, os.path.join(folder, "episodes.json.gz"))


def load(path):
    """rl.json with its runs' episodes from episodes.json.gz beside it, where they are not in it."""
    import gzip
    doc = json.load(open(path))
    side = os.path.join(os.path.dirname(os.path.abspath(path)), "episodes.json.gz")
    if doc["runs"] and "episodes" not in doc["runs"][0] and os.path.exists(side):
        for run, eps in zip(doc["runs"], json.loads(gzip.decompress(open(side, "rb").read()))):
            run["episodes"] = eps
    return doc


def write_doc(doc):
    text = open(DOC, encoding="utf-8").read()
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    common.write_text(DOC, head + BEGIN + "\n" + doc_block(doc) + "\n" + END + tail)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("out")
    ap.add_argument("--steps", type=int, default=6000, help="environment steps per training run (10 per episode)")
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--grid", type=int, default=2, help="the paper's low-resolution grid, 2 x 2")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--conditions", default="", help="comma-separated subset of the conditions (default: all)")
    ap.add_argument("--fixed", default="", help="the fix: comma-separated conditions whose changes are combined")
    ap.add_argument("--quick", action="store_true", help="a smoke run: 600 steps, one seed, two conditions, docs untouched")
    ap.add_argument("--training-only", action="store_true",
                    help="the training runs alone: no searches, no direct network, docs untouched (for long runs of one condition)")
    ap.add_argument("--from", dest="source", help="no training: the figures and docs/rl.md's tables from this rl.json")
    common.add_fitmat_option(ap)
    a = ap.parse_args()
    if a.source:
        doc = load(a.source)
        binary = common.fitmat(a.fitmat)
        os.environ.setdefault("FITMAT_LIBRARY", os.path.join(os.path.dirname(binary), "libfitmat.so.0"))
        work = tempfile.mkdtemp(prefix="fitmat-rl.")
        world = World(make_scans(binary, work, TRAIN), TRAIN, doc["grid"])
        if "baselines" not in doc:
            # Grid-search numbers alone (no training): added to a JSON written before they were.
            doc["baselines"] = baselines(world, World(make_scans(binary, work, HELD_OUT), HELD_OUT, doc["grid"]))
        save(doc, os.path.dirname(os.path.abspath(a.source)))
        figures(doc, world, a.out)
        write_doc(doc)
        return
    command = "studies/rl/study.py " + " ".join(sys.argv[1:])
    # The code that runs is the tree's now, not when the runs end.
    commit = subprocess.run(["git", "-C", common.ROOT, "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    if subprocess.run(["git", "-C", common.ROOT, "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                      text=True).stdout.strip():
        commit += " with uncommitted changes"
    binary = common.fitmat(a.fitmat)
    # The bindings load the private copy's library, not the tree's build.
    os.environ.setdefault("FITMAT_LIBRARY", os.path.join(os.path.dirname(binary), "libfitmat.so.0"))
    if a.quick:
        a.steps, a.seeds, a.conditions = 600, 1, a.conditions or "paper_td3_2,reward_relative"
    # 16 x 16 grids take about 40 times as long per step: named with --conditions only.
    conds = a.conditions.split(",") if a.conditions else [c for c in CONDITIONS if c != "grid_16x16"]
    unknown = [c for c in conds + (a.fixed.split(",") if a.fixed else []) if c not in CONDITIONS]
    if unknown:
        sys.exit(f"study: unknown condition(s) {', '.join(unknown)}; known: {', '.join(CONDITIONS)}")
    if a.fixed:
        fix = {"env": {}, "agent": {}}
        for c in a.fixed.split(","):
            for part in ("env", "agent"):
                fix[part].update(CONDITIONS[c].get(part, {}))
            if "grid" in CONDITIONS[c]:
                fix["grid"] = CONDITIONS[c]["grid"]
        CONDITIONS["fixed"] = fix
        conds.append("fixed")
    work = tempfile.mkdtemp(prefix="fitmat-rl.")
    names = TRAIN + HELD_OUT
    paths = make_scans(binary, work, names)
    train_paths, held_paths = paths[: len(TRAIN)], paths[len(TRAIN):]
    jobs = [(c, s, a.steps, a.grid, train_paths, held_paths) for c in conds for s in range(1, a.seeds + 1)]
    runs = []
    with concurrent.futures.ProcessPoolExecutor(a.jobs) as pool:
        for r in pool.map(train_one, jobs):
            runs.append(r)
            print(f"{r['condition']} seed {r['seed']}: first action {r['eval_first_mean']:.3f} of the best, "
                  f"worse than start {r['tail_worse_than_start']}, {r['seconds']:.0f} s", flush=True)
    world = World(train_paths, TRAIN, a.grid)
    held = World(held_paths, HELD_OUT, a.grid)
    model = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), platform.machine())
    machine = f"{model}, {os.cpu_count()} cores, Python {platform.python_version()}, no GPU used (PyTorch on the CPU)"
    doc = {"schema": "fitmat-rl-study/1", "machine": machine, "commit": commit, "command": command,
           "fixed": a.fixed.split(",") if a.fixed else [], "grid": a.grid, "steps": a.steps, "encoding": "u8", "train": TRAIN, "held_out": HELD_OUT,
           "conditions": {c: CONDITIONS[c] for c in conds}, "random_share": world.random_share,
           "summary": summarise(runs), "runs": runs}
    if a.training_only:
        save(doc, a.out)
        print("wrote", os.path.join(a.out, "rl.json"))
        return
    import torch
    torch.set_num_threads(1)
    predict, doc["direct_model"] = direct_model(binary, work, a.grid, (1, 2, 3) if not a.quick else (1,))
    doc["searches"] = {n: searches(held, i, predict(held.problems[i])) for i, n in enumerate(HELD_OUT)}
    doc["baselines"] = baselines(world, held)
    os.makedirs(a.out, exist_ok=True)
    save(doc, a.out)
    figures(doc, world, a.out)
    if not a.quick:
        write_doc(doc)
    print("wrote", os.path.join(a.out, "rl.json"))


if __name__ == "__main__":
    main()
