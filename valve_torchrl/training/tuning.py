"""The hyperparameter search's last step: its best trial as an ``agent/`` config.

``hparams_search=grade1_optuna`` runs hydra-optuna-sweeper, which writes
``<sweep dir>/optimization_results.yaml`` (``best_params``, ``best_value``) when the study ends.
:class:`WriteTunedAgent`, a Hydra callback of that search, then writes the best trial as an
``agent/`` option, the base agent (``ddpg_paper``) with the best trial's ``agent.*`` values, into
the search's own directory: ``<sweep dir>/tuned.yaml``. Library code never writes ``conf/``: the
documented make step ``make tune-accept SEARCH=<sweep dir>`` copies it to ``conf/agent/tuned.yaml``,
which is what ``python -m valve_torchrl.train curriculum=graded agent=tuned`` loads.
"""

from __future__ import annotations

import datetime
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml
from hydra.experimental.callback import Callback
from omegaconf import DictConfig, OmegaConf

from valve_torchrl.io import atomic_write_text

log = logging.getLogger(__name__)

__all__ = ["TUNED_FILE", "WriteTunedAgent", "render_tuned_agent"]

PREFIX = "agent."
TUNED_FILE = "tuned.yaml"  # in the search's directory; make tune-accept copies it to conf/agent/


def render_tuned_agent(best_params: Mapping[str, Any], best_value: float, base: str, source: str) -> str:
    """The ``agent/tuned.yaml`` text: `base` extended with the ``agent.*`` entries of `best_params`.

    Raises
    ------
    ValueError
        When `best_params` holds no ``agent.*`` key (nothing to write) or a key with another
        prefix (it would be silently lost: ``agent=tuned`` carries agent settings only).
    """
    other = sorted(k for k in best_params if not k.startswith(PREFIX))
    if other:
        raise ValueError(f"the search tuned {other}, which agent=tuned cannot carry: search agent.* keys only")
    if not best_params:
        raise ValueError("the search's best trial has no agent.* parameters")
    # A nested key (agent.caps.lambda_t) is written nested: a flat "caps.lambda_t" key is no field of
    # the agent's schema, so agent=tuned would fail to compose
    nested = OmegaConf.create({})
    for k, v in best_params.items():
        OmegaConf.update(nested, k[len(PREFIX):], v, force_add=True)
    values = OmegaConf.to_container(nested)
    header = (f"# Written by the hyperparameter search ({source}) on {datetime.date.today()}:\n"
              f"# its best trial, validation IAE {best_value:.6g}. Run the search again and\n"
              f"# `make tune-accept SEARCH=<its directory>` to replace it.\n")
    body = {"defaults": [base, "_self_"], "name": "tuned", **values}
    return header + yaml.safe_dump(body, sort_keys=False)


class WriteTunedAgent(Callback):
    """Hydra callback: at the end of an Optuna multirun, its best trial -> ``<sweep dir>/tuned.yaml``.

    Parameters
    ----------
    path : str, optional
        Where to write; None: ``tuned.yaml`` in the search's own directory.
    base : str
        The ``agent/`` option that the tuned agent extends.
    """

    def __init__(self, path: str | None = None, base: str = "ddpg_paper") -> None:
        self.path = Path(path) if path else None
        self.base = base
        self.sweep_dir: Path | None = None

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        self.sweep_dir = Path(str(config.hydra.sweep.dir))  # resolved once, as the sweeper does

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = self.sweep_dir or Path(str(config.hydra.sweep.dir))
        path = self.path or sweep_dir / TUNED_FILE
        results = sweep_dir / "optimization_results.yaml"
        if not results.is_file():
            log.warning("no %s: the search wrote no results, and no %s", results, path)
            return
        res = OmegaConf.to_container(OmegaConf.load(results))
        text = render_tuned_agent(res["best_params"], float(res["best_value"]), self.base, str(sweep_dir))
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, text)
        log.info("best trial (validation IAE %.6g) written to %s; `make tune-accept SEARCH=%s` makes it agent=tuned",
                 res["best_value"], path, sweep_dir)
