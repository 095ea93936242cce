"""The flight windows (data/flight_data.py) as the LightningDataModule that Trainer.fit takes."""

from __future__ import annotations

import lightning as L

from aermani.data.flight_data import FlightData


class FlightDataModule(FlightData, L.LightningDataModule):
    """FlightData with Lightning's data hooks; every method is FlightData's."""
