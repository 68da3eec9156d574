"""The HTTP face of the supervisor: `application.create_app` (the FastAPI app and its lifespan),
the routes under /api (`routes/`), operator tokens (`auth`), request limits (`body_limit`,
`limits`), answers no other page may frame (`no_framing`), the event bus, its stream and its webhook
(`bus`, `event_stream`, `notify`), the rows as the API shows them
(`schemas`, `public`), the datasets folder (`dataset_folder`), a run's export (`run_export`,
`export_review`) and uvicorn (`server`).

May import core, storage, `app.config`, app/runs (the scheduler it serves) and app/viz (the 3D
view it starts); never app/commands or app/reproduce.
"""
