"""What every process shares: model, scenario, reference, formation geometry, wire schema, bus."""
