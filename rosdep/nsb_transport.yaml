# rosdep keys of nsb_transport's Python dependencies that rosdistro does not define (pip
# packages, the versions of requirements.lock). Register once, then `rosdep install` resolves
# them with the rest of package.xml:
#   echo "yaml file://$PWD/rosdep/nsb_transport.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-nsb-transport.list
#   rosdep update
python3-backports-zstd-pip:
  debian:
    pip:
      packages: [backports.zstd]
  ubuntu:
    pip:
      packages: [backports.zstd]
python3-distributed-pip:
  debian:
    pip:
      packages: [dask, distributed]
  ubuntu:
    pip:
      packages: [dask, distributed]
python3-pyarrow-pip:
  debian:
    pip:
      packages: [pyarrow]
  ubuntu:
    pip:
      packages: [pyarrow]
python3-mcap-pip:
  debian:
    pip:
      packages: [mcap]
  ubuntu:
    pip:
      packages: [mcap]
python3-foxglove-sdk-pip:
  debian:
    pip:
      packages: [foxglove-sdk]
  ubuntu:
    pip:
      packages: [foxglove-sdk]
python3-websockets-pip:
  debian:
    pip:
      packages: [websockets]
  ubuntu:
    pip:
      packages: [websockets]
