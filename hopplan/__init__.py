"""hopplan: plan and check propellantless hop (self-toss) maneuvers of free-flying robots."""
