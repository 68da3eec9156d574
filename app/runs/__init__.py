"""A practice run's life on the server, from queued to ended.

`scheduler.JobRunner` queues runs, starts each in a worker of its own and carries the operator's
requests; `worker_link.WorkerLink` talks to one run's worker and turns its reports into rows and
events (`recorder`, `phases`, `trajectories`), the reset ledger's entries (`reset_ledger`) and the
answers of live queries (`live_queries`). The worker (`worker`) builds and trains the run, in a
process (`local_executor`) or a Ray actor (`ray_executor`), both behind the `executor` protocol;
`messages` is everything that crosses between it and the server. `long_horizon` runs the
operator's long-horizon queries, `observers` tells the 3D view, `errors` is what a request is refused with.

May import core, sim, storage, `app.config` and `app.assembly`; of the HTTP face only what a run
is published as (`app.api.bus`, `app.api.public`, `app.api.schemas`), and of the 3D view only the
kitchen it mirrors (`app.viz.remote`, once a view watches); never app/commands or app/reproduce.
"""
