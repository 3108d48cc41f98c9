// Empty fragment shader (discards everything): isolates the cost of the geometry stages, as
// in the paper's benchmark.
layout(location = 0) out vec4 out_color;
void main() {
    discard;
}
