// The orthonormal frame of a direction (the twin of tubejax/_frame.py); FRAME_HELPER_THRESHOLD
// from tubejax._constants (glsl_defines()).

// Rows: unit ray direction and two unit vectors completing a right-handed frame.
void ray_frame(vec3 direction, out vec3 frame[3]) {
    vec3 d = direction / length(direction);
    // Helper axis: the world axis least aligned with d (never parallel to it).
    vec3 helper = abs(d.x) < FRAME_HELPER_THRESHOLD ? vec3(1.0, 0.0, 0.0) : vec3(0.0, 1.0, 0.0);
    vec3 y = cross(d, helper);
    y = y / length(y);
    vec3 z = cross(d, y);
    frame[0] = d;
    frame[1] = y;
    frame[2] = z;
}
