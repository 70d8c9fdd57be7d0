function params = inloc_params(data_dir)
% The fields of InLoc_demo's setup_project_ht_WUSTL.m params that its DensePV and loaders read,
% pointed at the dataset root data_dir (shared by densepv.m and loaders.m). The query focal
% length, params.data.q.fl, is set by each driver from the photos' width.
params = struct();
params.data.dir = data_dir;
params.data.db.dir = 'database';
params.data.db.scan.dir = fullfile(params.data.db.dir, 'scans');
params.data.db.scan.matformat = '.ptx.mat';
params.data.db.cutout.dir = fullfile(params.data.db.dir, 'cutouts');
params.data.db.trans.dir = fullfile(params.data.db.dir, 'alignments');
params.data.q.dir = 'query/iphone7';
end
