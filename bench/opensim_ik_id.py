"""OpenSim 4.6's planar inverse kinematics and inverse dynamics of OpenSim's subject01 walk, timed.

The reference of issue 23 target 1: what OpenSim itself takes for the trial the pipeline
processes in ``bench/run.py``. OpenSim's ``InverseKinematicsTool`` fits the scaled planar
``gait10dof18musc`` model (Seth; based on Delp et al. 1990) to the trial's markers (every
marker the model and the file share, weight 1: the tool's least-squares fit, Lu & O'Connor
1999), then its ``InverseDynamicsTool`` computes the generalised forces of those coordinates with
the trial's ground reaction forces (6 Hz low-pass, muscles excluded), as OpenSim's example
pipeline does. Model loading counts, the ``import opensim`` does not. Run as a script
(``python -m bench.opensim_ik_id``), it prints one JSON line: the CPU and wall seconds of the IK
and ID tool runs, model loading included, and the rows ID wrote (last line of its output:
OpenSim prints the model's description before it).
"""

from __future__ import annotations

import json
import shutil
import tempfile
import time
from pathlib import Path

FOLDER = Path(__file__).resolve().parents[2] / "shared" / "data" / "opensim_gait2354"
MODEL = "gait10dof18musc_subject01.osim"
TRIAL = "subject01_walk1"
ID_CUTOFF_HZ = 6.0  # OpenSim's example ID setup low-passes the coordinates at 6 Hz


def _trc_markers(path: Path) -> set[str]:
    """The marker names in a TRC file's fourth header line."""
    names = path.read_text().splitlines()[3].split("\t")[2:]
    return {n.strip() for n in names if n.strip()}


def ik_and_id(osim, work: Path) -> None:
    """Load the planar model, run IK on the walk's markers, then ID on IK's coordinates."""
    trc = FOLDER / f"{TRIAL}.trc"
    model = osim.Model(str(FOLDER / MODEL))
    model.initSystem()
    in_file = _trc_markers(trc)
    tasks = osim.IKTaskSet()
    markers = model.getMarkerSet()
    for k in range(markers.getSize()):
        name = markers.get(k).getName()
        if name in in_file:
            task = osim.IKMarkerTask()
            task.setName(name)
            task.setApply(True)
            task.setWeight(1.0)
            tasks.cloneAndAppend(task)
    data = osim.MarkerData(str(trc))
    ik = osim.InverseKinematicsTool()
    ik.setModel(model)
    ik.set_IKTaskSet(tasks)
    ik.setMarkerDataFileName(str(trc))
    ik.setStartTime(data.getStartFrameTime())
    ik.setEndTime(data.getLastFrameTime())
    ik.setOutputMotionFileName(str(work / "ik.mot"))
    ik.set_report_errors(False)
    ik.setResultsDir(str(work))
    if not ik.run():
        raise SystemExit("OpenSim's IK failed")

    loads = osim.ExternalLoads(str(FOLDER / f"{TRIAL}_grf.xml"), True)
    loads.setDataFileName(str(FOLDER / f"{TRIAL}_grf.mot"))
    loads.printToXML(str(work / "external_loads.xml"))
    model = osim.Model(str(FOLDER / MODEL))  # ID's own model, loaded as its tool would
    tool = osim.InverseDynamicsTool()
    tool.setModel(model)
    tool.setCoordinatesFileName(str(work / "ik.mot"))
    tool.setExternalLoadsFileName(str(work / "external_loads.xml"))
    tool.setLowpassCutoffFrequency(ID_CUTOFF_HZ)
    tool.setStartTime(data.getStartFrameTime())
    tool.setEndTime(data.getLastFrameTime())
    tool.setResultsDir(str(work))
    tool.setOutputGenForceFileName("inverse_dynamics.sto")
    excluded = osim.ArrayStr()
    excluded.append("Muscles")
    tool.setExcludedForces(excluded)
    if not tool.run():
        raise SystemExit("OpenSim's ID failed")


def main() -> None:
    import opensim as osim

    osim.Logger.setLevelString("error")
    work = Path(tempfile.mkdtemp(prefix="bench_opensim_"))
    try:
        cpu, wall = time.process_time(), time.perf_counter()
        ik_and_id(osim, work)
        cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
        lines = (work / "inverse_dynamics.sto").read_text().splitlines()
        frames = len(lines) - lines.index("endheader") - 2  # the column names follow it
    finally:
        shutil.rmtree(work, ignore_errors=True)
    print(json.dumps({"cpu_s": cpu, "wall_s": wall, "id_rows": frames}))


if __name__ == "__main__":
    main()
