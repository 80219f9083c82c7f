# needlepick container. Not built on the development machines (no Docker engine there): kept
# correct by construction, using the same scripts/setup as a bare Debian 12 machine.
FROM debian:bookworm AS build
ENV DEBIAN_FRONTEND=noninteractive
WORKDIR /src
COPY scripts/setup scripts/setup
RUN apt-get update && apt-get install -y --no-install-recommends ca-certificates && scripts/setup
COPY . .
RUN scripts/build -DCMAKE_BUILD_TYPE=Release

# `docker build --target test .` runs the README's test command headless.
FROM build AS test
RUN scripts/test

FROM debian:bookworm AS runtime
ENV DEBIAN_FRONTEND=noninteractive
# The binaries find config/ at the source path they were built with, so keep /src.
COPY --from=build /src/scripts/setup /src/scripts/setup
RUN apt-get update && apt-get install -y --no-install-recommends ca-certificates \
    && /src/scripts/setup && rm -rf /var/lib/apt/lists/*
COPY --from=build /src/build/bin /src/build/bin
COPY --from=build /src/config /src/config
RUN useradd --system --create-home --home-dir /home/needlepick needlepick
USER needlepick
WORKDIR /src
EXPOSE 8080
# Inside the container the server must listen on all interfaces to be reachable through the
# published port; outside a container needlepick listens on loopback only.
ENTRYPOINT ["/src/build/bin/needlepick"]
CMD ["run", "--config", "/src/config/system.sim.json", "--listen", "0.0.0.0:8080"]
