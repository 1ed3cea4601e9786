"""The daemon and what it needs of the operating system: the asyncio service (daemon, made
of one file per seam: bus, intake, estimation_loop, output, reload, lifecycle over base),
Prometheus metrics (metrics, metrics_scrape, metrics_http), systemd notifications
(notify), the learned state kept across restarts (state) and the reload worker thread
(worker)."""
