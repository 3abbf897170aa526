/* libjpeg-turbo reference timing for BENCHMARKS.md only: decode a JPEG from memory into a
   preallocated RGB buffer N times; report thread-CPU and wall time per decode. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <jpeglib.h>
static double now(clockid_t c){struct timespec t;clock_gettime(c,&t);return t.tv_sec*1e3+t.tv_nsec/1e6;}
static int cmp(const void*a,const void*b){double x=*(double*)a,y=*(double*)b;return x<y?-1:x>y;}
int main(int argc,char**argv){
  if(argc<3){fprintf(stderr,"usage: %s file.jpg iterations\n",argv[0]);return 2;}
  FILE*f=fopen(argv[1],"rb"); if(!f){perror(argv[1]);return 1;}
  fseek(f,0,SEEK_END); long n=ftell(f); fseek(f,0,SEEK_SET);
  unsigned char*buf=malloc(n); if(fread(buf,1,n,f)!=(size_t)n){return 1;} fclose(f);
  int it=atoi(argv[2]); double*cpu=malloc(sizeof(double)*it),*wall=malloc(sizeof(double)*it);
  unsigned char*out=NULL; int w=0,h=0;
  for(int i=-20;i<it;i++){
    double c0=now(CLOCK_THREAD_CPUTIME_ID),w0=now(CLOCK_MONOTONIC);
    struct jpeg_decompress_struct d; struct jpeg_error_mgr e;
    d.err=jpeg_std_error(&e); jpeg_create_decompress(&d);
    jpeg_mem_src(&d,buf,n); jpeg_read_header(&d,TRUE);
    d.out_color_space=JCS_RGB; jpeg_start_decompress(&d);
    w=d.output_width;h=d.output_height;
    if(!out) out=malloc((size_t)w*h*3);
    while(d.output_scanline<d.output_height){JSAMPROW r=out+(size_t)d.output_scanline*w*3;jpeg_read_scanlines(&d,&r,1);}
    jpeg_finish_decompress(&d); jpeg_destroy_decompress(&d);
    if(i>=0){cpu[i]=now(CLOCK_THREAD_CPUTIME_ID)-c0;wall[i]=now(CLOCK_MONOTONIC)-w0;}
  }
  qsort(cpu,it,sizeof(double),cmp);qsort(wall,it,sizeof(double),cmp);
  printf("libjpeg-turbo %s %dx%d %ld bytes: cpu min %.3f ms median %.3f ms | wall min %.3f ms median %.3f ms (n=%d)\n",
    argv[1],w,h,n,cpu[0],cpu[it/2],wall[0],wall[it/2],it);
  return 0;
}
