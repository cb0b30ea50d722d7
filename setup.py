"""ament_python build of llm_nar_ros: executables land in lib/llm_nar_ros, where `ros2 run` looks."""

from glob import glob

from setuptools import find_packages, setup

package_name = "llm_nar_ros"

# The compiled LNS core (core/_lns_native.cpp, C++17 through pybind11): optional, since core/lns.py plans the
# same without it, only slower. -ffp-contract=off keeps the ALNS weights' arithmetic the same as Python's.
try:
    from pybind11.setup_helpers import Pybind11Extension

    ext_modules = [Pybind11Extension(f"{package_name}.core._lns_native", [f"{package_name}/core/_lns_native.cpp"],
                                     depends=[f"{package_name}/core/_lns_search.hpp"], cxx_std=17,
                                     extra_compile_args=["-O2", "-ffp-contract=off"], optional=True)]
except ImportError:  # no pybind11 in the build environment: the Python core alone
    ext_modules = []

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(include=[package_name, f"{package_name}.*"]),
    ext_modules=ext_modules,
    # Shipped weights, the benchmark maps the evaluation uses and the paper's figures travel inside the Python package.
    package_data={package_name: ["weights/*.pt", "weights/*.md", "weights/smollm2-mapf-lora/*",
                                 "weights/smollm2-mapf-lora-dagger/*", "weights/smollm2-mapf-lora-next/*",
                                 "eval/maps/*.map", "eval/paper_figures.json"]},
    include_package_data=True,
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml"]),
        (f"share/{package_name}/params", glob("params/*.yaml")),
        (f"share/{package_name}/msg_schemas", glob("msg_schemas/*.json")),
        (f"share/{package_name}/rviz", glob("rviz/*.rviz")),
        (f"share/{package_name}/foxglove", glob("foxglove/*.json")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="llm_nar_ros developers",
    maintainer_email="dev@llm-nar-ros.invalid",
    description="MAPF for a mecanum robot fleet with LLM-NAR (LLM + GNN neural algorithmic reasoner)",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "llm-nar = llm_nar_ros.cli:main",
            "kinematic_sim = llm_nar_ros.nodes.kinematic_sim:main",
            "mocap = llm_nar_ros.nodes.mocap:main",
            "grid_state = llm_nar_ros.nodes.grid_state:main",
            "dispatcher = llm_nar_ros.nodes.dispatcher:main",
            "expert = llm_nar_ros.nodes.expert:main",
            "episode_monitor = llm_nar_ros.nodes.episode_monitor:main",
            "bag_record = llm_nar_ros.nodes.bag_record:main",
            "bag_play = llm_nar_ros.nodes.bag_play:main",
            "gnn_nar = llm_nar_ros.nodes.gnn_nar:main",
            "llm_prompter = llm_nar_ros.nodes.llm_prompter:main",
            "fusion = llm_nar_ros.nodes.fusion:main",
            "fleet_probe = llm_nar_ros.nodes.fleet_probe:main",
            "fleet_view = llm_nar_ros.nodes.fleet_view:main",
            "lifelong_planner = llm_nar_ros.nodes.lifelong_planner:main",
            "task_manager = llm_nar_ros.nodes.task_manager:main",
        ],
    },
)
