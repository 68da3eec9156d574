# `docker compose up` starts the supervisor as `make run` does: dashboard and API on
# http://localhost:8000/, the viser 3D view on http://localhost:8080/, history in the dbap-var volume.
services:
  dbap:
    build: .
    image: dbap:0.1.0
    ports:
      - "8000:8000"  # browser UI, REST API (/api, /docs), live events (/api/events)
      - "8080:8080"  # viser 3D view of the practice scene
    environment:
      DBAP_PORT: "8000"
      DBAP_VISER_PORT: "8080"
    volumes:
      - dbap-var:/app/var  # dbap.sqlite, run checkpoints, cached demonstrations
    stop_signal: SIGTERM  # runs stop cleanly at an episode boundary
    stop_grace_period: 60s
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/api/info', timeout=3)"]
      interval: 30s
      timeout: 5s
      start_period: 20s
    restart: unless-stopped

volumes:
  dbap-var:
