"""The app: the one place that wires the simulator (sim), the algorithm (core) and the database
(storage) together, behind three doors — the server, `dbap practice` and `dbap reproduce`.

    runs/       a practice run's life on the server: scheduling, its worker and executors, the
                messages between them, recording what it reports
    api/        the HTTP face: the FastAPI app, its routes, auth, the event bus, exports
    viz/        the live 3D views (viser)
    reproduce/  the paper's suites, their tables and plots
    commands/   the `dbap` CLI, one module a sub-command
    config.py   the server's settings (DBAP_*), read by every door
    assembly.py a run built from its RunConfig, the same for every door

Each package's docstring says what it may import of the others, and tests/test_import_graph.py
holds it to that; core, sim and storage never import app.
"""
