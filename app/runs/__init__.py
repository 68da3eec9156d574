"""A practice run's life on the server, from queued to ended.

The scheduler (`scheduler.JobRunner`) queues runs and starts each in a worker of its own
(`worker`: the code that trains, in a process of `local_executor` or an actor of `ray_executor`);
`messages` is everything that crosses between the two. The server's side turns what a worker
reports into rows and events (`recorder`, `phases`, `trajectories`), keeps the book of human resets
(`reset_ledger`) and answers the operator's long-horizon queries (`long_horizon`).

May import core, sim and storage, `app.config` and `app.assembly`; of the HTTP face only what a run
is published as (`app.api.bus`, `app.api.public`, `app.api.schemas`), never its routes or the app.
"""
