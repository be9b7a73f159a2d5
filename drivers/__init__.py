"""Hardware drivers: stages (serial, CAN) and cameras. No calibration math here."""
