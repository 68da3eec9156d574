"""The /api routes, one module a resource, each an `APIRouter` that `app.api.application` mounts;
the server's live parts (the runner, the sessions, the bus, the settings) reach them through
`app.api.deps`."""
