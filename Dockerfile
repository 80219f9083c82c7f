# needlepick container. Not built on the development machines (no Docker engine there): kept
# correct by construction, using the same scripts/setup as a bare Debian 12 machine.
#   docker build -t needlepick .                 # build stage + runtime image
#   docker build --target test .                 # runs the README's test command headless
#   docker run -p 127.0.0.1:8080:8080 needlepick # then open the URL it prints (host 127.0.0.1)
FROM debian:bookworm AS build
ENV DEBIAN_FRONTEND=noninteractive
WORKDIR /src
# The set-up installs the Debian packages and, when web/package.json is there, the npm packages
# of the status page (into web/node_modules): copy just those first so the layer caches.
COPY scripts/setup scripts/setup
COPY web/package.json web/package-lock.json web/
RUN apt-get update && apt-get install -y --no-install-recommends ca-certificates && scripts/setup
COPY . .
RUN scripts/build -DCMAKE_BUILD_TYPE=Release

# `docker build --target test .` runs the README's test command headless (chromium included).
FROM build AS test
RUN scripts/test

FROM debian:bookworm AS runtime
ENV DEBIAN_FRONTEND=noninteractive
# The binaries find config/ and web/ at the source path they were built with, so keep /src.
COPY --from=build /src/scripts/setup /src/scripts/setup
COPY --from=build /src/web/package.json /src/web/package-lock.json /src/web/
RUN apt-get update && apt-get install -y --no-install-recommends ca-certificates \
    && /src/scripts/setup && rm -rf /var/lib/apt/lists/*
COPY --from=build /src/build/bin /src/build/bin
COPY --from=build /src/config /src/config
COPY --from=build /src/web /src/web
RUN useradd --system --create-home --home-dir /home/needlepick needlepick
USER needlepick
WORKDIR /src
EXPOSE 8080
# Inside the container the server listens on all interfaces so that the published port reaches
# it (publish it on the host's loopback: -p 127.0.0.1:8080:8080); outside a container needlepick
# listens on loopback only. SCHED_FIFO is usually refused in a container: the control thread
# then runs with the default scheduler and says so in the printed line's "warnings".
HEALTHCHECK --interval=10s --timeout=3s --start-period=30s --retries=3 \
  CMD ["/src/build/bin/needlepick", "health", "--listen", "127.0.0.1:8080"]
ENTRYPOINT ["/src/build/bin/needlepick"]
CMD ["run", "--config", "/src/config/system.sim.json", "--listen", "0.0.0.0:8080"]
