# Local replanner on the goal's distance field: goal_replan's field-of-view search towards the window cell
# closest to the goal on the static map, stepping only onto cells free of and not next to a visible moving
# obstacle. It reads what the observation shows with guidance.field (the window's goal distances), not the
# obstacles' routes; the imitation teacher train.imitation=field_replan (hybridnav/experts.py).
name: field_replan
