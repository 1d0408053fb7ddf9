"""What every process shares about the world: model, scenario, reference, formation geometry, sensors."""
