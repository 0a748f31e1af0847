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
