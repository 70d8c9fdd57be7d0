% Writes crates/synth/tests/data/imresize_octave.txt: Octave's imresize(I, 1/8) (image package)
% of the deterministic pattern of rp_synth::imresize::fixture_pattern, for sizes that are and
% are not multiples of 8. Usage: octave-cli -q tools/inloc_reference/imresize_fixture.m <out.txt>
pkg load image
args = argv();
out = args{1};
fid = fopen(out, 'w');
sizes = [203 157; 128 96; 64 48];
for s = 1:rows(sizes)
  w = sizes(s, 1); h = sizes(s, 2);
  I = zeros(h, w, 3, 'uint8');
  [X, Y] = meshgrid(0:w-1, 0:h-1);
  for c = 0:2
    v = mod(X .* X * 7 + Y * 13 + c * 101 + floor(X .* Y / 5) + mod(floor(X / 9) + floor(Y / 7), 2) * 90, 256);
    I(:, :, c + 1) = uint8(v);
  end
  R = imresize(I, 1/8);
  fprintf(fid, 'size %d %d %d %d\n', w, h, columns(R), rows(R));
  v = double(R(:));
  for k = 1:20:numel(v)
    fprintf(fid, '%d ', v(k:min(k + 19, numel(v))));
    fprintf(fid, '\n');
  end
end
fclose(fid);
