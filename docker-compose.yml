# `docker compose up` starts the supervisor as `make run` does: dashboard and API on
# http://localhost:8000/, the viser 3D view on http://localhost:8080/, history in the dbap-var volume;
# and beside it the simulated kitchen as a robot behind the robot server (`robot`), as a robot's own
# computer would serve it, which runs can practise on as "kitchen" (docs/robot.md). Both sides take
# the robot token from DBAP_ROBOT_TOKEN: `DBAP_ROBOT_TOKEN=$(python -c 'import secrets;
# print(secrets.token_urlsafe(32))') docker compose up`.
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
      DBAP_ROBOTS: '{"kitchen": {"address": "robot:50051", "token": "${DBAP_ROBOT_TOKEN:?set DBAP_ROBOT_TOKEN}"}}'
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

  robot:
    image: dbap:0.1.0  # the supervisor's image: the robot server and the kitchen are in the same package
    depends_on: [dbap]  # built by the dbap service
    command: ["dbap", "robot", "serve", "--sim", "kitchen", "--elements", "slider,cabinet",
              "--host", "0.0.0.0", "--port", "50051"]
    environment:
      DBAP_ROBOT_TOKEN: "${DBAP_ROBOT_TOKEN:?set DBAP_ROBOT_TOKEN}"  # hashed at start, never written
    expose:
      - "50051"  # gRPC, reached by the supervisor only (no published port)
    stop_signal: SIGTERM  # the robot stops moving, then the server ends
    restart: unless-stopped

volumes:
  dbap-var:
