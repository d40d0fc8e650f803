# volstyle for CPU farm nodes: Debian 12, Mesa lavapipe. Built with the same
# dependency script as the README and CI.
#   docker build -f docker/Dockerfile -t volstyle .
#   docker run --rm -v /farm/spool:/spool volstyle serve --spool /spool
# NVIDIA nodes: run the same image with the NVIDIA container toolkit
# (--gpus all, NVIDIA_DRIVER_CAPABILITIES=graphics,compute); its Vulkan ICD is
# then listed by `volstyle devices` and preferred over lavapipe.
FROM debian:12
WORKDIR /src/volstyle
COPY . .
RUN bash docker/build.sh && cmake --install build --prefix /usr/local && rm -rf build
ENTRYPOINT ["volstyle"]
CMD ["serve", "--spool", "/spool"]
