// Blinn-Phong with a headlight, two-sided: the twin of tubejax.render.shade.
// AMBIENT, DIFFUSE, SPECULAR, SHININESS come from the prepended #defines.
// `view_dir` points from the eye into the scene.
vec3 shade(vec3 albedo, vec3 normal, vec3 view_dir) {
    vec3 n = normal * (dot(normal, view_dir) > 0.0 ? -1.0 : 1.0);
    vec3 light = -view_dir;
    vec3 half_vector = light;  // headlight: light and view coincide
    float diff = clamp(dot(n, light), 0.0, 1.0);
    float spec = pow(clamp(dot(n, half_vector), 0.0, 1.0), SHININESS);
    return clamp(albedo * (AMBIENT + DIFFUSE * diff) + SPECULAR * spec, 0.0, 1.0);
}
