"""Monte Carlo campaigns: a scenario run many times with dispersed parameters.

- :mod:`~flatfloor.campaign.dispersion`  ``KEY=EXPR`` expressions (normal, uniform, choice, …)
- :mod:`~flatfloor.campaign.criteria`    success criteria ``METRIC OP NUMBER``
- :mod:`~flatfloor.campaign.definition`  the campaign, its fingerprint and each run's draws
- :mod:`~flatfloor.campaign.worker`      one run in a worker process
- :mod:`~flatfloor.campaign.backends`    local processes or a Dask cluster
- :mod:`~flatfloor.campaign.journal`     ``runs.jsonl``: resumable storage
- :mod:`~flatfloor.campaign.stats`       the per-run table and the statistics
- :mod:`~flatfloor.campaign.plots`       histograms and scatter plots
- :mod:`~flatfloor.campaign.report`      ``summary.html``
- :mod:`~flatfloor.campaign.runner`      :func:`run_campaign`, which ties them together

Example::

    from flatfloor.campaign import Campaign, LocalBackend, run_campaign

    c = Campaign.from_text("circle", 20, ["plant.mass=normal(221.67, 5)", "seed"],
                           ["e_xy_m<0.05"], seed=1, overrides=["floor.map=default"])
    report = run_campaign(c, "out/mass", backend=LocalBackend(2))
    print(report.summary["success_rate"])
"""

from flatfloor.campaign.backends import DaskBackend, LocalBackend
from flatfloor.campaign.criteria import Criterion, parse_criterion
from flatfloor.campaign.definition import Campaign, ResolvedCampaign, RunSpec, resolve
from flatfloor.campaign.dispersion import Dispersion, parse_dispersion
from flatfloor.campaign.errors import CampaignError
from flatfloor.campaign.journal import Journal, RunRecord
from flatfloor.campaign.runner import CampaignReport, run_campaign
from flatfloor.campaign.stats import CampaignTable, metric_statistics, summarize

__all__ = [
    "Campaign",
    "CampaignError",
    "CampaignReport",
    "CampaignTable",
    "Criterion",
    "DaskBackend",
    "Dispersion",
    "Journal",
    "LocalBackend",
    "ResolvedCampaign",
    "RunRecord",
    "RunSpec",
    "metric_statistics",
    "parse_criterion",
    "parse_dispersion",
    "resolve",
    "run_campaign",
    "summarize",
]
