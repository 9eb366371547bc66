"""The source nodes' epoch: their backend starts at a common epoch, on a grid-aligned
ticker (:class:`EpochSource`, the mixin of ``adcs_source``, ``gyro_driver``,
``optical_head``)."""
from __future__ import annotations

from lct_ff.errors import LctFfError
from lct_ff.ros.diagnostics import OK, WARN
from lct_ff.ros.timing import (
    DATA_TICKER_TIMEOUT_S,
    DataTicker,
    GridTicker,
    create_grid_timer,
    next_ms,
)

EPOCH_DESCRIPTION = ('Common epoch of the simulated motion (ns since 1970, ROS time); sample k '
                     'is stamped epoch + k/rate. 0 = the start-up time (the first /clock '
                     'under use_sim_time); -1 = wait until it is set (the bench sets it once '
                     'every node has joined the graph). It can be set only once.')


class EpochSource:
    """Mixin of the source nodes: the backend starts at the epoch, on a grid-aligned timer.

    The node provides ``params`` (with ``backend`` and ``epoch_ns``), ``BACKENDS`` (the
    registry), ``period_ns`` and ``on_tick``; it calls :meth:`init_epoch` after declaring
    its parameters and :meth:`check_epoch_change` from its parameter validation.
    """

    def init_epoch(self) -> None:
        self.backend = None
        self.timer = None
        self.epoch_ns = None
        epoch = self.params['epoch_ns']
        if epoch == 0 and self.now_ns() > 0:
            epoch = next_ms(self.now_ns())
        if epoch > 0:
            self.start_backend(epoch)
        else:
            # waiting for /clock (epoch 0 under use_sim_time) or for the epoch to be set (-1)
            self.timer = self.create_timer(self.period_ns * 1e-9, self.on_tick)

    def start_backend(self, epoch_ns: int, skip_past: bool = True) -> None:
        """Start the backend at ``epoch_ns``. ``skip_past``: a source (re)started after its
        epoch (from its parameter file) publishes from now on; an epoch *set* at run time
        (the bench) may already have passed when the request is handled under load, and the
        samples since are then published at the first tick (catch-up), none skipped."""
        factory = self.BACKENDS[self.params['backend']]
        self.backend = factory(self, dict(self.params.values), epoch_ns)
        if skip_past and hasattr(self.backend, 'start_at'):
            self.backend.start_at(self.now_ns())
        # a simulated backend computes its first block now, before the epoch when the bench
        # set it ahead: its first-call costs (~15 ms) then delay no sample
        self.prepare_backend()
        self.epoch_ns = epoch_ns
        self.start_ticker()
        self.get_logger().info(f'{self.params["backend"]} backend started, epoch {epoch_ns} ns')

    def start_ticker(self) -> None:
        """The ticker of the running backend (at start, and again when a managed source is
        re-activated: :class:`lct_ff.ros.lifecycle.ManagedSource`)."""
        epoch_ns = self.epoch_ns
        self._stop_timer()
        wait = getattr(self.backend, 'wait_for_data', None)
        if wait is not None and not self.get_parameter('use_sim_time').value:
            # samples on the device's own clock: publish each as it arrives (DataTicker)
            self.timer = DataTicker(self, wait, self.on_tick, DATA_TICKER_TIMEOUT_S)
        else:
            self.timer = create_grid_timer(self, self.period_ns, epoch_ns, self.on_tick)

    def prepare_backend(self) -> None:
        """Let a backend that computes samples in blocks (the sim backends' ``prepare()``)
        compute its next one now: at start-up, and in ``on_tick`` after publishing."""
        if hasattr(self.backend, 'prepare'):
            self.backend.prepare()

    def check_epoch_change(self, values: dict) -> None:
        """Refuse a new ``epoch_ns`` once the backend runs (the motion would jump)."""
        if getattr(self, 'backend', None) is not None and values['epoch_ns'] != self.epoch_ns \
                and values['epoch_ns'] != self.params['epoch_ns']:
            raise LctFfError(f"parameter 'epoch_ns' can be set only once: the source runs "
                             f'since epoch {self.epoch_ns} ns')

    def epoch_changed(self, changed: dict) -> None:
        epoch = changed.get('epoch_ns')
        if epoch is not None and self.backend is None and epoch > 0:
            self.start_backend(int(epoch), skip_past=False)

    def backend_ready(self, now_ns: int) -> bool:
        """In ``on_tick``: start under ``use_sim_time`` at the first clock; True if running."""
        if self.backend is None and self.params['epoch_ns'] == 0 and now_ns > 0:
            self.start_backend(next_ms(now_ns))
        return self.backend is not None

    def source_status(self, values: dict):
        """``/diagnostics`` status of a source: waiting for its epoch, its backend's fault, or OK.

        ``values`` (the node's own keys) are extended with the backend's ``diagnostics()``.
        """
        if hasattr(self.backend, 'diagnostics'):
            values.update(self.backend.diagnostics())
        if self.backend is None:
            return WARN, 'waiting for the epoch (or the first /clock)', values
        if getattr(self.backend, 'fault', ''):          # hardware backends (lct_ff.drivers)
            return WARN, self.backend.fault, values
        return OK, 'publishing', values

    def _stop_timer(self) -> None:
        if isinstance(self.timer, (GridTicker, DataTicker)):
            self.timer.cancel()
            self.timer.join()
        elif self.timer is not None:
            self.destroy_timer(self.timer)
        self.timer = None

    def close(self) -> None:
        self._stop_timer()
        if self.backend is not None:
            self.backend.close()
