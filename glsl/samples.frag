// The samples of a multisample frame laid out as a sample image: output texel q (of a
// target u_factor times the size) is sample u_cell_sample[cell] of pixel q / u_factor, the
// sample that lies in that cell of the pixel (tubejax/_style.py; cells row-major from the
// top, GL rows run from the bottom). The host finishes the sample image (tubejax/_post.py).
uniform sampler2DMS u_color;
uniform sampler2DMS u_data;
uniform int u_factor;
uniform int u_cell_sample[16];

layout(location = 0) out vec4 out_color;
layout(location = 1) out vec4 out_data;

void main() {
    ivec2 q = ivec2(gl_FragCoord.xy);
    ivec2 p = q / u_factor;
    int cell = (u_factor - 1 - q.y % u_factor) * u_factor + q.x % u_factor;
    int s = u_cell_sample[cell];
    out_color = texelFetch(u_color, p, s);
    out_data = texelFetch(u_data, p, s);
}
