"""A Lightning callback that writes training curves and the current class template graphs to a Rerun file.

    daft-worldmodel fit --config worldmodel/configs/synthetic_step1.yaml --rerun.path outputs/step1.rrd
"""

from __future__ import annotations

import lightning.pytorch as pl
import rerun.blueprint as rrb

from data.output import send_blueprint
from data.recording import RecordingCallback
from worldmodel.graphs import DAFTGraphs
from worldmodel.training.modules import WorldModelModule
from worldmodel.views.show import APP_ID, log_class_graphs


class RerunTraining(RecordingCallback):
    """Log the training losses and sparsity every ``every_n_steps`` optimiser steps, and at each validation the
    validation metrics, the edge count of every class and the hard class template graphs, on the ``step`` timeline;
    the recording opens with the graphs in tabs beside a plot per metric.

    Args:
        path: the ``.rrd`` file to write; ``None`` switches the callback off.
        every_n_steps: optimiser steps between two logs of the training scalars.
    """

    application_id = APP_ID

    def __init__(self, path: str | None = None, every_n_steps: int = 50) -> None:
        super().__init__(path)
        if every_n_steps < 1:
            raise ValueError(f"every_n_steps must be at least 1, got {every_n_steps}")
        self.every_n_steps = every_n_steps
        self.laid_out = False

    def layout(self, trainer: pl.Trainer, graphs: DAFTGraphs) -> rrb.Blueprint:
        """The class graphs in tabs on the left, a plot per scalar metric on the right (one scale each): sent at
        the first validation, once the metric names are known."""
        names = sorted(name for name, value in trainer.callback_metrics.items()
                       if name.startswith(("train/", "val/", "graph/")) and value.numel() == 1)
        return rrb.Blueprint(
            rrb.Horizontal(
                rrb.Tabs(*(rrb.GraphView(origin=f"graphs/{g.class_name}", name=g.class_name) for g in graphs.class_templates)),
                rrb.Grid(*(rrb.TimeSeriesView(origin=f"metrics/{name}", name=name, plot_legend=rrb.PlotLegend(visible=False))
                           for name in names)),
                column_shares=[2, 3],
            ),
            collapse_panels=True,
        )

    def on_train_batch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule, outputs, batch, batch_idx) -> None:
        if self.rec is not None and trainer.global_step % self.every_n_steps == 0:
            self.log_metrics(trainer, ("train/",))

    def on_validation_end(self, trainer: pl.Trainer, pl_module: WorldModelModule) -> None:
        if self.rec is None or trainer.sanity_checking:
            return
        self.log_metrics(trainer, ("val/", "graph/"))
        graphs = pl_module.graphs()
        log_class_graphs(self.rec, graphs)
        if not self.laid_out:
            send_blueprint(self.rec, self.layout(trainer, graphs))  # reaches the file also under RERUN=off
            self.laid_out = True
        self.rec.flush()
