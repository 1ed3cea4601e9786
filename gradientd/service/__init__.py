"""The daemon and what it needs of the operating system: the asyncio service (daemon),
Prometheus metrics (metrics), systemd notifications (notify), the learned state kept
across restarts (state) and the reload worker thread (worker)."""
