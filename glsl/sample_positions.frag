// The driver's sample positions (gl_SamplePosition, from the pixel's bottom-left corner) and
// ids, written into a multisample target (tubejax.gl._render.msaa_positions reads them).
layout(location = 0) out vec4 out_position;

void main() {
    out_position = vec4(gl_SamplePosition, float(gl_SampleID), 1.0);
}
