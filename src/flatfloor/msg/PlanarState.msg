# The state of a planar platform with a reaction wheel, x = [x, y, θ, ẋ, ẏ, θ̇, ω_w]
# (flatfloor DESIGN §1). World frame "world" (origin at the floor's centre, z up), SI units.
# Used for the exact values inside flatfloor's messages; a time derivative (ẋ) uses the same
# fields for the rates of the same quantities.
float64 x            # position [m]
float64 y            # position [m]
float64 theta        # heading [rad], not wrapped (a lap adds 2π)
float64 vx           # world-frame velocity [m/s]
float64 vy           # world-frame velocity [m/s]
float64 omega        # yaw rate θ̇ [rad/s]
float64 wheel_speed  # reaction-wheel speed ω_w relative to the body [rad/s]
