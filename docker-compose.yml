# `docker compose up`: the service on port 8080, its SQLite file on a named
# volume. The first start prints the admin login URL: `docker compose logs`.
name: caisson-watch
services:
  caisson-watch:
    build: .
    image: caisson-watch:latest
    ports:
      - "8080:8080"
    environment:
      CAISSON_WATCH_ADDR: 0.0.0.0:8080
      CAISSON_WATCH_DB: /data/caisson-watch.db
      CAISSON_WATCH_LOG_FORMAT: json
      # For automation, an admin token besides the one made at first start:
      # CAISSON_WATCH_ADMIN_TOKEN: a long random value
    volumes:
      - caisson-data:/data
    healthcheck:
      test: ["CMD", "curl", "-fsS", "http://127.0.0.1:8080/api/v1/health"]
      interval: 10s
      timeout: 3s
      retries: 3
      start_period: 10s
    # SIGTERM lets requests in flight finish and the WAL be checkpointed.
    stop_signal: SIGTERM
    stop_grace_period: 30s
    restart: unless-stopped
volumes:
  caisson-data:
