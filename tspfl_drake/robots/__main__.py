"""``python -m tspfl_drake.robots``: rewrites the shipped model files of the checkout's
``models/`` folder (the pendulum URDFs and the two sagittal LittleDogs) from their generators."""

from pathlib import Path

from tspfl_drake.robots.littledog_sagittal import write_shipped_sagittal
from tspfl_drake.robots.loading import write_shipped_pendula

models = Path(__file__).resolve().parents[2] / "models"
for path in write_shipped_pendula(models / "pendulum"):
    print("wrote", path)
print("wrote", write_shipped_sagittal(models / "littledog" / "littledog_sagittal.urdf"))
print(
    "wrote",
    write_shipped_sagittal(models / "littledog" / "littledog_sagittal_front.urdf", pivot="front"),
)
