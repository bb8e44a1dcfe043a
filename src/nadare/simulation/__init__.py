"""The time loop: stopping, schedules, diagnostics, failure detection."""
