fn main() {
    let mut cfg = data_synth::Config::default();
    cfg.scene.width = 192; cfg.scene.height = 144; cfg.scene.objects = (0, 0); cfg.scene.camera_translation = 0.15;
    let s = data_synth::generate(&cfg, 21, 2);
    let (w, h) = (192, 144);
    let f1 = epiflow::plane::Plane::from_vec(w, h, s.frame1.clone());
    let f2 = epiflow::plane::Plane::from_vec(w, h, s.frame2.clone());
    let r = epiflow::solver::refine(&f1, &f2, &Default::default(), None).unwrap();
    let n = w*h;
    let err: Vec<f32> = (0..n).map(|i| if s.occluded[i] {0.0} else {((r.forward.u()[i]-s.forward[i]).powi(2)+(r.forward.v()[i]-s.forward[n+i]).powi(2)).sqrt()}).collect();
    let mut img = vec![0f32; 3*w*h];
    for y in 0..h { for x in 0..w { let i=y*w+x; img[y*3*w+x]=s.frame1[i]; img[y*3*w+w+x]=(err[i]/2.0).min(1.0); img[y*3*w+2*w+x]= if s.occluded[i] {1.0} else {0.0}; } }
    epiflow::io::image::write_gray_png(std::path::Path::new("/tmp/scene2.png"), &epiflow::plane::Plane::from_vec(3*w, h, img)).unwrap();
    println!("{}", serde_json::to_string(&s.meta.camera).unwrap());
}
