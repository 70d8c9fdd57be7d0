% loaders.m: InLoc's own dataset loaders (InLoc_demo's load_WUSTL_transformation.m,
% parse_WUSTL_cutoutname.m + P_db.m, and the query preparation of parfor_densePV.m: imread of
% params.data.q.dir/<queryname>, imresize(I, 1/8), fl = params.data.q.fl / 8, K with the
% principal point at W/2, H/2), called unmodified on a dataset in the InLoc layout; every pose
% and query camera they derive is written out as text for rightplace's golden fixtures
% (crates/inloc/tests/data/reference/, checked by crates/inloc/tests/reference.rs).
%
% Called by run_loaders.sh, which sets: inloc_demo, data_dir, imglist, out_dir.

pkg load image
addpath(fullfile(inloc_demo, 'functions', 'wustl_function'));
addpath(fullfile(inloc_demo, 'functions', 'utils'));

% The fields of setup_project_ht_WUSTL.m's params that these functions read, pointed at data_dir.
params = inloc_params(data_dir);
dslevel = 8^-1;   % parfor_densePV.m's shrink

% 1. Every alignment file, through load_WUSTL_transformation.
files = sort(glob(fullfile(data_dir, params.data.db.trans.dir, '*', 'transformations', '*_trans_*.txt')));
fid = fopen(fullfile(out_dir, 'alignments.txt'), 'w');
fprintf(fid, '# file (relative to database/alignments) then P_after row by row (load_WUSTL_transformation)\n');
for k = 1:numel(files)
  [~, P_after] = load_WUSTL_transformation(files{k});
  rel = files{k}(numel(fullfile(data_dir, params.data.db.trans.dir)) + 2:end);
  fprintf(fid, '%s', rel); fprintf(fid, ' %.17g', P_after'); fprintf(fid, '\n');
end
fclose(fid);

% 2. Every cut-out name, through parse_WUSTL_cutoutname + P_db (camera from floor, 3x4).
files = sort(glob(fullfile(data_dir, params.data.db.cutout.dir, '*', '*', '*.jpg')));
fid = fopen(fullfile(out_dir, 'cutouts.txt'), 'w');
fprintf(fid, '# cut-out (as ImgList topNname names it) theta phi then P_db row by row\n');
for k = 1:numel(files)
  dbname = files{k}(numel(fullfile(data_dir, params.data.db.cutout.dir)) + 2:end);
  info = parse_WUSTL_cutoutname(dbname);
  Pdb = P_db(dbname, params);
  fprintf(fid, '%s %.17g %.17g', dbname, info.theta, info.phi); fprintf(fid, ' %.17g', Pdb'); fprintf(fid, '\n');
end
fclose(fid);

% 3. The ImgList as ht_top10_densePV_localization.m reads it (queryname, topNname{j}, P{j} for
% the top 10), the scan and alignment each candidate's name leads to, and each query as
% parfor_densePV.m prepares it.
loaded = load(imglist, 'ImgList');
ImgList = loaded.ImgList;
PV_topN = 10;
fid = fopen(fullfile(out_dir, 'imglist.txt'), 'w');
fq = fopen(fullfile(out_dir, 'queries.txt'), 'w');
fprintf(fid, '# queryname rank topNname scan_exists trans_exists then P{rank} row by row (NaN = failure)\n');
fprintf(fq, '# queryname full_width full_height width height fl K(1,3) K(2,3) pixel_sum pixel_weighted_sum\n');
for ii = 1:numel(ImgList)
  qname = ImgList(ii).queryname;
  for jj = 1:min(PV_topN, numel(ImgList(ii).topNname))
    dbname = ImgList(ii).topNname{jj};
    this_floorid = strsplit(dbname, '/'); this_floorid = this_floorid{1};
    info = parse_WUSTL_cutoutname(dbname);
    scan = fullfile(params.data.dir, params.data.db.scan.dir, this_floorid, [info.scene_id, '_scan_', info.scan_id, params.data.db.scan.matformat]);
    trans = fullfile(params.data.dir, params.data.db.trans.dir, this_floorid, 'transformations', [info.scene_id, '_trans_', info.scan_id, '.txt']);
    P = ImgList(ii).P{jj};
    if isempty(P), P = nan(3, 4); end
    fprintf(fid, '%s %d %s %d %d', qname, jj, dbname, exist(scan, 'file') == 2, exist(trans, 'file') == 2);
    fprintf(fid, ' %.17g', P'); fprintf(fid, '\n');
  end
  qpath = fullfile(params.data.dir, params.data.q.dir, qname);
  if exist(qpath, 'file') ~= 2
    error('loaders: %s (ImgList(%d).queryname) is not in %s', qname, ii, params.data.q.dir);
  end
  I = imread(qpath);
  params.data.q.fl = size(I, 2) * 28 / 36;   % setup_project_ht_WUSTL.m: 4032 * 28 / 36
  Iq = imresize(I, dslevel);
  fl = params.data.q.fl * dslevel;
  K = [fl, 0, size(Iq, 2)/2.0; 0, fl, size(Iq, 1)/2.0; 0, 0, 1];
  v = double(Iq(:));
  fprintf(fq, '%s %d %d %d %d %.17g %.17g %.17g %d %d\n', qname, size(I, 2), size(I, 1), size(Iq, 2), size(Iq, 1), ...
          fl, K(1, 3), K(2, 3), sum(v), sum(v .* (1:numel(v))'));
  [~, stem] = fileparts(qname);
  imwrite(Iq, fullfile(out_dir, 'shrunk', [stem, '.png']));
end
fclose(fid);
fclose(fq);
