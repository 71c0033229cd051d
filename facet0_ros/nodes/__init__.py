"""Driver nodes of the cell: arm_driver, ft_driver, camera_driver (each a pure core plus a thin lifecycle node)."""
