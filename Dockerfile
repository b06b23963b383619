# caisson-watch: the service on its embedded SQLite database, kept in /data.
FROM rust:1.95-slim-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo build --release --locked --bin caisson-watch

FROM debian:bookworm-slim
# curl only for the healthcheck.
RUN apt-get update \
    && apt-get install -y --no-install-recommends curl \
    && rm -rf /var/lib/apt/lists/* \
    && useradd --system --uid 10001 --home-dir /data caisson \
    && mkdir -p /data && chown caisson /data
COPY --from=build /src/target/release/caisson-watch /usr/local/bin/caisson-watch
# The web page's files; the binary's default is the source tree it was built in.
COPY --from=build /src/static /usr/share/caisson-watch/static
USER caisson
WORKDIR /data
ENV CAISSON_WATCH_ADDR=0.0.0.0:8080 \
    CAISSON_WATCH_DB=/data/caisson-watch.db \
    CAISSON_WATCH_STATIC_DIR=/usr/share/caisson-watch/static
EXPOSE 8080
VOLUME /data
HEALTHCHECK --interval=10s --timeout=3s --start-period=10s --retries=3 \
    CMD curl -fsS http://127.0.0.1:8080/api/v1/health || exit 1
STOPSIGNAL SIGTERM
CMD ["caisson-watch", "serve"]
