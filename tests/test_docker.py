"""The Dockerfiles, checked without a Docker engine: what they install and copy, and that the
Jetson image's runtime stack is the one CI exercises on Python 3.8 (tests/test_runtime_compat.py)."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def instructions(path):
    text = (ROOT / path).read_text().replace("\\\n", " ")
    return [(m.group(1).upper(), m.group(2).strip()) for m in re.finditer(r"^\s*([A-Za-z]+)\s+(.*)$", text, re.M)
            if not m.group(0).lstrip().startswith("#")]


def test_jetson_image_is_jetpack_46_python38_without_torch():
    ins = instructions("docker/jetson.Dockerfile")
    args = dict(a.split("=", 1) for kind, a in ins if kind == "ARG" and "=" in a)
    assert args["L4T_BASE"].endswith("l4t-base:r32.7.1")  # JetPack 4.6
    assert args["ORT_WHEEL"] == "onnxruntime==1.10.0"
    runs = " ".join(a for kind, a in ins if kind == "RUN")
    assert "python3.8 -m venv" in runs and "requirements-jetson.txt" in runs
    for kind, arg in ins:
        if kind == "COPY":
            for src in arg.split()[:-1]:
                assert (ROOT / src).exists(), f"COPY source {src} missing"
    assert ("ENTRYPOINT", '["smartbsp"]') in ins


def test_jetson_pins_meet_the_projects_minimums_and_ci_uses_them():
    pins = dict(line.split("==") for line in (ROOT / "docker/requirements-jetson.txt").read_text().splitlines()
                if line and not line.startswith("#"))
    assert pins["numpy"] == "1.19.5" and not {"torch", "scipy", "onnx"} & set(pins)
    ci = (ROOT / ".ci/run").read_text()
    assert "-r docker/requirements-jetson.txt" in ci and '"onnxruntime==1.10.0"' in ci
    deploy_extra = (ROOT / "pyproject.toml").read_text().split("deploy = [", 1)[1].split("]", 1)[0]
    assert '"numpy>=1.19"' in deploy_extra and '"onnxruntime>=1.10"' in deploy_extra


def test_dev_image_runs_the_readme_test_command():
    ins = instructions("docker/dev.Dockerfile")
    runs = " ".join(a for kind, a in ins if kind == "RUN")
    assert '"torch==2.13.0"' in runs and "/whl/cpu" in runs and '-e ".[dev]"' in runs
    assert ("CMD", '["python", "-m", "pytest"]') in ins
    readme = (ROOT / "README.md").read_text()
    assert "python -m pytest" in readme


def test_jetson_image_and_pip_route_avoid_numpys_openblas_illegal_instruction():
    """numpy 1.19.5's aarch64 wheel dies with "Illegal instruction" on Jetson boards unless
    OPENBLAS_CORETYPE names the core (numpy issue 18131); 1.19.4 predates the bug."""
    pins = dict(line.split("==") for line in (ROOT / "docker/requirements-jetson.txt").read_text().splitlines()
                if line and not line.startswith("#"))
    ins = instructions("docker/jetson.Dockerfile")
    env = " ".join(a for kind, a in ins if kind == "ENV").split()
    if pins["numpy"] != "1.19.4":
        assert "OPENBLAS_CORETYPE=ARMV8" in env
        first_run = next(i for i, (kind, _) in enumerate(ins) if kind == "RUN")
        env_at = next(i for i, (kind, a) in enumerate(ins) if kind == "ENV" and "OPENBLAS_CORETYPE" in a)
        assert env_at < first_run  # the build imports numpy too
    nano = (ROOT / "README.md").read_text().split("## On the Jetson Nano", 1)[1].split("\n## ", 1)[0]
    assert "export OPENBLAS_CORETYPE=ARMV8" in nano
    assert "pip install -r docker/requirements-jetson.txt onnxruntime==1.10.0" in nano


def test_ci_checks_every_jetson_pin_has_an_aarch64_cp38_wheel():
    ci = (ROOT / ".ci/run").read_text().replace("\\\n", " ")
    line = next(x for x in ci.splitlines() if "pip download" in x)
    for flag in ("--platform manylinux2014_aarch64", "--python-version 38", "--only-binary=:all:",
                 "-r docker/requirements-jetson.txt", "onnxruntime==1.10.0"):
        assert flag in line
    assert line.lstrip().startswith("if ! ") and "exit 1" in ci.split("pip download", 1)[1].split("fi", 1)[0]


def test_jetson_ros_image_is_noetic_on_jetpack_46_with_the_runtime_on_python38():
    ins = instructions("docker/jetson-ros.Dockerfile")
    args = dict(a.split("=", 1) for kind, a in ins if kind == "ARG" and "=" in a)
    assert args["ROS_BASE"].startswith("dustynv/ros:noetic-") and args["ROS_BASE"].endswith("-l4t-r32.7.1")
    jetson = dict(a.split("=", 1) for kind, a in instructions("docker/jetson.Dockerfile") if kind == "ARG" and "=" in a)
    assert args["ORT_WHEEL"] == jetson["ORT_WHEEL"]  # one runtime stack for both images
    runs = " ".join(a for kind, a in ins if kind == "RUN")
    assert "python3.8 -m venv /opt/venv" in runs and "-r /tmp/requirements-jetson.txt" in runs
    # tf2's compiled binding rebuilt for the venv's Python 3.8, and the image checks that it imports
    assert "tf2_ros tf2_py" in runs and "-DPYTHON_EXECUTABLE=/opt/venv/bin/python" in runs
    assert "import rospy, tf2_ros, deploy.ros_node" in runs
    for pin in re.findall(r'"([A-Za-z_]+)[=<>]=?[^"]*"', runs):
        assert re.search(rf'"{pin}==', runs) or pin in ("pip", "setuptools"), f"{pin} is not pinned"
    for kind, arg in ins:
        if kind == "COPY":
            for src in arg.split()[:-1]:
                assert (ROOT / src).exists(), f"COPY source {src} missing"
    assert ("ENTRYPOINT", '["/usr/local/bin/smartbsp-ros-env", "smartbsp", "ros"]') in ins
    assert 'source "%s/setup.bash"' in runs and "source /opt/ros_py38/setup.bash" in runs
    env_at = next(i for i, (kind, a) in enumerate(ins) if kind == "ENV" and "OPENBLAS_CORETYPE=ARMV8" in a)
    assert env_at < next(i for i, (kind, _) in enumerate(ins) if kind == "RUN")  # as docker/jetson.Dockerfile


def test_ci_installs_the_ros_packages_the_node_asks_for():
    from deploy.ros import ROS_APT_PACKAGES

    ci = (ROOT / ".ci/run").read_text()
    listed = re.search(r'ROS_APT="([^"]*)"', ci.replace("\\\n", "")).group(1).split()
    assert listed == ROS_APT_PACKAGES.split()
    readme = (ROOT / "README.md").read_text()
    assert "docker/jetson-ros.Dockerfile" in readme and "smartbsp ros" in readme
