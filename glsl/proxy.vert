// Vertex shader of the billboard proxies: the proxy pass (proxy.comp) wrote the clip-space
// corners; the piece each quad belongs to goes to the fragment shader as a flat index.
layout(location = 0) in vec4 in_position;
layout(std430, binding = 8) readonly buffer SlotPiece { int slot_piece[]; };
flat out int v_piece;

void main() {
    gl_Position = in_position;
    v_piece = slot_piece[gl_VertexID >> 2];  // 4 vertices per slot (indexed draw: the index)
}
