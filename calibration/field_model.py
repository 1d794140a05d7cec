"""Which field the fit expected at each reading: the site field, plus a reference
magnetometer's variation, plus (optionally) a total field and dip floated per block."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from calibration.errors import CalibrationInputError
from calibration.result import Estimate

FIELD_SOURCES = ("site", "reference")  # what the per-reading variation came from


@dataclass(frozen=True)
class FieldBlock:
    """One block of readings with its own floated field: ``label`` as given, dip in rad."""

    label: int
    n_readings: int
    total_field: Estimate  # nT
    dip: Estimate  # rad

    def to_dict(self) -> dict[str, Any]:
        return {
            "label": self.label,
            "n_readings": self.n_readings,
            "total_field": self.total_field.to_dict(),
            "dip": self.dip.to_dict(),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str) -> FieldBlock:
        return cls(
            int(d["label"]),
            int(d["n_readings"]),
            Estimate.from_dict(d["total_field"], f"{where}.total_field"),
            Estimate.from_dict(d["dip"], f"{where}.dip"),
        )


@dataclass(frozen=True)
class FieldModel:
    """``source`` "site" (constant field) or "reference" (site field + per-reading
    variation); ``floated`` the quantities floated per block ("total_field", "dip"),
    ``blocks`` their values (the first block holds the site field: it is the anchor)."""

    source: str = "site"
    floated: tuple[str, ...] = ()
    blocks: tuple[FieldBlock, ...] = ()
    iterations: int = 0

    def __post_init__(self) -> None:
        if self.source not in FIELD_SOURCES:
            raise CalibrationInputError(
                f"field: source {self.source!r}; expected one of {', '.join(FIELD_SOURCES)}"
            )

    def to_dict(self) -> dict[str, Any]:
        return {
            "source": self.source,
            "floated": list(self.floated),
            "blocks": [b.to_dict() for b in self.blocks],
            "iterations": self.iterations,
        }

    @classmethod
    def from_dict(cls, d: Any, where: str) -> FieldModel:
        if not isinstance(d, dict):
            raise CalibrationInputError(f"{where}: field: expected an object")
        try:
            return cls(
                str(d.get("source", "site")),
                tuple(str(q) for q in d.get("floated", ())),
                tuple(
                    FieldBlock.from_dict(b, f"{where}: field.blocks[{k}]")
                    for k, b in enumerate(d.get("blocks", ()))
                ),
                int(d.get("iterations", 0)),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise CalibrationInputError(f"{where}: field: missing or bad field {exc}") from None
