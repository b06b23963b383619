# `docker compose up`: the service on port 8080, its SQLite file on a named
# volume. The first start prints the admin login URL: `docker compose logs`.
#
# `docker compose --profile postgres up`: besides it, PostgreSQL and two replicas
# of the service on it (ports 8081 and 8082; put a load balancer in front), each
# answering any request. Set POSTGRES_PASSWORD in the environment or an .env file.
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
  postgres:
    profiles: [postgres]
    image: postgres:17
    environment:
      POSTGRES_USER: caisson
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-change-me}
      POSTGRES_DB: caisson_watch
    volumes:
      - caisson-pg:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "caisson", "-d", "caisson_watch"]
      interval: 5s
      timeout: 3s
      retries: 10
      start_period: 10s
    restart: unless-stopped
  caisson-watch-pg:
    profiles: [postgres]
    build: .
    image: caisson-watch:latest
    deploy:
      replicas: 2
    ports:
      - "8081-8082:8080"
    environment:
      CAISSON_WATCH_ADDR: 0.0.0.0:8080
      CAISSON_WATCH_DB: postgres://caisson:${POSTGRES_PASSWORD:-change-me}@postgres:5432/caisson_watch
      CAISSON_WATCH_LOG_FORMAT: json
    depends_on:
      postgres:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "curl", "-fsS", "http://127.0.0.1:8080/api/v1/health"]
      interval: 10s
      timeout: 3s
      retries: 3
      start_period: 10s
    stop_signal: SIGTERM
    stop_grace_period: 30s
    restart: unless-stopped
volumes:
  caisson-data:
  caisson-pg:
